#include "track_reactor.h"

#include <glog/logging.h>

#include <algorithm>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "proto_conversion.h"

namespace vo::server {

namespace v1 = ::vo::v1;

TrackReactor::TrackReactor(VoService* service, grpc::CallbackServerContext* context,
                           const absl::StatusOr<std::string>& principal)
    : service_(service),
      context_(context),
      window_(std::max(1, service->options().limits.max_frames_in_flight)) {
  service_->metrics()->StreamStarted(StreamKind::kTrack);
  const bool accepted = service_->RegisterStream(this);
  const absl::Duration max_duration = service_->options().max_stream_duration;
  const bool arm_alarm = accepted && principal.ok() && max_duration > absl::ZeroDuration();
  Actions actions;
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (!accepted) {
      EndLocked(absl::UnavailableError("server is shutting down"));
    } else if (!principal.ok()) {
      LOG(INFO) << "Track stream refused: " << principal.status();
      EndLocked(principal.status());
    }
    if (arm_alarm) {
      alarm_armed_ = true;
      PinLocked();  // dropped by the alarm callback
    }
    actions = NextActionsLocked();
  }
  if (arm_alarm) ArmAlarm(max_duration);
  Act(actions);
}

void TrackReactor::ArmAlarm(absl::Duration max_duration) {
  alarm_.Set(absl::ToChronoTime(absl::Now() + max_duration),
             [this, max_duration](bool fired) { OnAlarm(fired, max_duration); });
  // Only now may ReleaseHolds cancel it (a drain can reach us before Set
  // returns, and a Cancel before Set would be lost); Act checks again.
  std::lock_guard<std::mutex> lock(mu_);
  alarm_set_ = true;
}

void TrackReactor::OnReadDone(bool ok) {
  Actions actions;
  v1::Frame frame;
  {
    std::lock_guard<std::mutex> lock(mu_);
    read_in_flight_ = false;
    if (finished_locked()) return;  // a read that completed after Finish
    if (!ok) {
      // The client half-closed (or the stream broke): finish once every
      // frame read so far has been answered.
      reads_done_ = true;
      EndLocked(absl::OkStatus());
      actions = NextActionsLocked();
    } else {
      PinLocked();  // HandleFrame works without the lock
      handling_frame_ = true;
      frame = std::move(request_);
    }
  }
  if (ok) {
    HandleFrame(std::move(frame));
    std::lock_guard<std::mutex> lock(mu_);
    handling_frame_ = false;
    actions = NextActionsLocked();
    UnpinLocked();
  }
  Act(actions);
}

void TrackReactor::OnWriteDone(bool ok) {
  Actions actions;
  {
    std::lock_guard<std::mutex> lock(mu_);
    write_in_flight_ = false;
    if (ok) {
      ++answers_written_;
    } else {
      write_failed_ = true;
      answers_.clear();
      EndLocked(absl::CancelledError("the client went away (write failed)"));
    }
    actions = NextActionsLocked();
  }
  Act(actions);
}

void TrackReactor::OnCancel() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    cancelled_ = true;
    answers_.clear();
    EndLocked(absl::CancelledError("stream cancelled"));
  }
  MaybeFinish();
}

void TrackReactor::OnDone() {
  service_->UnregisterStream(this);
  std::shared_ptr<Session> session;
  {
    std::lock_guard<std::mutex> lock(mu_);
    session = std::move(session_);
  }
  if (session != nullptr) session->DetachStream();
  service_->metrics()->StreamEnded(StreamKind::kTrack);
  delete this;
}

TrackReactor::Actions TrackReactor::NextActionsLocked() {
  Actions a;
  if (!finished_locked()) {
    if (!write_in_flight_ && !answers_.empty() && !cancelled_ && !write_failed_) {
      response_ = std::move(answers_.front());
      answers_.pop_front();
      write_in_flight_ = true;
      a.write = true;
    }
    const size_t in_window =
        static_cast<size_t>(frames_outstanding_) + answers_.size() + (write_in_flight_ ? 1 : 0);
    if (!read_in_flight_ && !handling_frame_ && !reads_done_ && !ending_locked() && !cancelled_ &&
        in_window < static_cast<size_t>(window_)) {
      read_in_flight_ = true;
      a.read = true;
    }
  }
  PinLocked();
  return a;
}

void TrackReactor::Act(const Actions& a) {
  if (a.write) StartWrite(&response_);
  if (a.read) StartRead(&request_);
  Unpin();
}

// From gRPC's executor: `fired` when the stream reached its maximum
// duration, false when ReleaseHolds cancelled the alarm.
void TrackReactor::OnAlarm(bool fired, absl::Duration max_duration) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (fired) {
      EndLocked(absl::DeadlineExceededError(absl::StrCat(
          "the Track stream reached the server's maximum duration of ",
          absl::FormatDuration(max_duration),
          " (--max_stream_duration_s); the session is kept: resume it on a new stream")));
    }
    alarm_armed_ = false;  // nothing left to cancel
    UnpinLocked();
  }
  MaybeFinish();
}

void TrackReactor::FailStream(absl::Status status) {
  LOG(INFO) << "Track stream refused: " << status;
  std::lock_guard<std::mutex> lock(mu_);
  EndLocked(std::move(status));
}

std::shared_ptr<Session> TrackReactor::SessionFor(const v1::Frame& frame) {
  std::shared_ptr<Session> session;
  {
    std::lock_guard<std::mutex> lock(mu_);
    session = session_;
  }
  if (session != nullptr) {
    if (frame.session_id().empty() || frame.session_id() == session->id()) return session;
    FailStream(absl::InvalidArgumentError(
        absl::StrCat("frame ", frame.frame_index(), " names session '", frame.session_id(),
                     "' but this stream belongs to session '", session->id(), "'")));
    return nullptr;
  }
  if (frame.session_id().empty()) {
    FailStream(
        absl::InvalidArgumentError("the first frame of a Track stream must carry session_id"));
    return nullptr;
  }
  absl::StatusOr<std::shared_ptr<Session>> found =
      service_->FindAuthorized(context_, frame.session_id());
  if (!found.ok()) {
    FailStream(found.status());
    return nullptr;
  }
  session = *std::move(found);
  session->AttachStream();
  std::lock_guard<std::mutex> lock(mu_);
  session_ = session;
  return session;
}

void TrackReactor::HandleFrame(v1::Frame frame) {
  std::shared_ptr<Session> session = SessionFor(frame);
  if (session == nullptr) return;
  if (session->closed()) {
    return FailStream(
        absl::NotFoundError(absl::StrCat("session '", session->id(), "' was closed")));
  }
  // Out of order within this stream; whether a frame is a replay is the
  // session's business.
  const uint64_t index = frame.frame_index();
  absl::Status rejection;
  if (last_index_.has_value() && index <= *last_index_) {
    rejection = absl::InvalidArgumentError(absl::StrCat(
        "frame index ", index, " does not increase (the previous frame of this stream was ",
        *last_index_, ")"));
  } else {
    last_index_ = index;
  }
  {
    std::lock_guard<std::mutex> lock(mu_);
    ++frames_outstanding_;
    ++frames_read_;
  }
  session->Submit(IncomingFrameFromProto(std::move(frame)), std::move(rejection),
                  [this](FrameAnswer answer) { OnFrameDone(std::move(answer)); });
}

void TrackReactor::OnFrameDone(FrameAnswer answer) {
  v1::PoseUpdate update = PoseUpdateFromAnswer(answer);
  Actions actions;
  {
    std::lock_guard<std::mutex> lock(mu_);
    --frames_outstanding_;
    if (!cancelled_ && !write_failed_) answers_.push_back(std::move(update));
    actions = NextActionsLocked();
  }
  Act(actions);
}

bool TrackReactor::IdleLocked() const {
  return frames_outstanding_ == 0 && !write_in_flight_ &&
         (answers_.empty() || cancelled_ || write_failed_);
}

bool TrackReactor::ReleaseHolds() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    // The stream is ending for another reason: the alarm's pin must go.
    if (!ending_locked() || !alarm_armed_ || !alarm_set_ || alarm_cancelled_) return true;
    alarm_cancelled_ = true;
  }
  // Its callback (on another thread) drops the pin and calls MaybeFinish.
  alarm_.Cancel();
  return false;
}

void TrackReactor::StopOutsidePins() { service_->UnregisterStream(this); }

absl::Status TrackReactor::DrainStatus() const {
  return absl::UnavailableError("server is shutting down; frames already received were answered");
}

std::string TrackReactor::FinishLogLineLocked(const absl::Status& status) const {
  // Parsed by the end-to-end shutdown test: every frame read is answered.
  return absl::StrCat("Track stream of session ",
                      session_ != nullptr ? ShortSessionId(session_->id()) : "-", " ends (",
                      status.ToString(), "): ", frames_read_, " frames read, ", answers_written_,
                      " answered");
}

}  // namespace vo::server
