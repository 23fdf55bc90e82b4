#include "watch_reactor.h"

#include <optional>
#include <utility>

#include "proto_conversion.h"

namespace vo::server {

namespace v1 = ::vo::v1;

WatchReactor::WatchReactor(VoService* service, grpc::CallbackServerContext* context,
                           const v1::WatchSessionRequest& request)
    : service_(service) {
  service_->metrics()->StreamStarted(StreamKind::kWatch);
  absl::StatusOr<std::shared_ptr<Session>> session =
      absl::UnavailableError("server is shutting down");
  if (service_->RegisterStream(this)) {
    session = service_->FindAuthorized(context, request.session_id());
  }
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (session.ok()) {
      const std::optional<uint64_t> last = (*session)->last_processed_index();
      live_from_ = last.has_value() ? *last + 1 : 0;
      next_index_ = request.has_from_frame() ? request.from_frame() : live_from_;
      session_ = *session;
    } else {
      EndLocked(session.status());
    }
  }
  // Poses appended from here on notify us; ones appended before are
  // picked up by the cursor below.
  if (session.ok()) (*session)->AddWatcher(this);
  bool write = false;
  {
    std::lock_guard<std::mutex> lock(mu_);
    write = NextWriteLocked();
  }
  Act(write);
}

void WatchReactor::OnWriteDone(bool ok) {
  bool write = false;
  {
    std::lock_guard<std::mutex> lock(mu_);
    write_in_flight_ = false;
    if (!ok) EndLocked(absl::CancelledError("the watcher went away (write failed)"));
    write = NextWriteLocked();
  }
  Act(write);
}

void WatchReactor::OnCancel() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    EndLocked(absl::CancelledError("watch cancelled"));
  }
  MaybeFinish();
}

void WatchReactor::OnDone() {
  StopOutsidePins();
  service_->metrics()->StreamEnded(StreamKind::kWatch);
  delete this;
}

void WatchReactor::PinForNotify() {
  std::lock_guard<std::mutex> lock(mu_);
  PinLocked();
}

void WatchReactor::NotifyAndUnpin() {
  bool write = false;
  {
    std::lock_guard<std::mutex> lock(mu_);
    write = NextWriteLocked();
    UnpinLocked();
  }
  Act(write);
}

bool WatchReactor::NextWriteLocked() {
  PinLocked();
  if (finished_locked() || write_in_flight_ || ending_locked() || session_ == nullptr) {
    return false;
  }
  // Lock order: our lock -> the trajectory's (a leaf) / the session's.
  std::optional<TrajectoryEntry> entry = session_->trajectory().FirstAtOrAfter(next_index_);
  if (entry.has_value()) {
    response_ = PoseUpdateFromEntry(*entry, /*replayed=*/entry->frame_index < live_from_);
    next_index_ = entry->frame_index + 1;
    write_in_flight_ = true;
    return true;
  }
  if (session_->closed()) EndLocked(absl::OkStatus());  // everything sent; the session is gone
  return false;
}

void WatchReactor::Act(bool write) {
  if (write) StartWrite(&response_);
  Unpin();
}

void WatchReactor::StopOutsidePins() {
  service_->UnregisterStream(this);
  std::shared_ptr<Session> session;
  {
    std::lock_guard<std::mutex> lock(mu_);
    session = session_;
  }
  if (session != nullptr) session->RemoveWatcher(this);
}

absl::Status WatchReactor::DrainStatus() const {
  return absl::UnavailableError("server is shutting down");
}

}  // namespace vo::server
