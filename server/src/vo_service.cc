#include "vo_service.h"

#include <glog/logging.h>
#include <grpcpp/alarm.h>

#include <algorithm>
#include <deque>
#include <iterator>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "proto_conversion.h"
#include "session.h"
#include "status_conversion.h"
#include "vo/core/stereo_odometry.h"
#include "vo/core/trajectory_io.h"

namespace vo::server {
namespace {

namespace v1 = ::vo::v1;

constexpr size_t kMaxLabelBytes = 256;

std::string ShortId(const std::string& id) { return ShortSessionId(id); }

// ---------------------------------------------------------------------------
// TrackReactor: one per Track stream.
//
// State machine (all under mu_, released before any Start*/Finish):
// - At most one read and one write in flight.
// - A read frame is submitted to its session; the session answers it later
//   on a worker thread (OnFrameDone). Answers queue in `answers_` and are
//   written one at a time, in order.
// - The next read starts only while fewer than `window_` frames are between
//   "read" and "written": that is the per-stream backpressure.
// - Every way out (client half-close, stream error, cancel, drain, failed
//   write) sets `final_status_` once; MaybeFinish() calls Finish exactly
//   once, when no frame is outstanding, no write is in flight, and nobody
//   holds a pin. A pin is taken by any code that works on the reactor
//   without the lock (Act, the drain), so the reactor cannot be finished
//   and deleted under it. `delete this` happens only in OnDone.
// - With a maximum stream duration, an alarm holds a pin from the start
//   until it fires (setting DEADLINE_EXCEEDED) or is cancelled because the
//   stream ends for another reason; either way its callback drops the pin.
class TrackReactor final : public grpc::ServerBidiReactor<v1::Frame, v1::PoseUpdate>,
                           public DrainableStream {
 public:
  TrackReactor(VoService* service, grpc::CallbackServerContext* context,
               absl::StatusOr<std::string> principal)
      : service_(service),
        context_(context),
        window_(std::max(1, service->options().limits.max_frames_in_flight)),
        principal_(principal.ok() ? *principal : std::string()) {
    service_->metrics()->StreamStarted(StreamKind::kTrack);
    const bool accepted = service_->RegisterStream(this);
    const absl::Duration max_duration = service_->options().max_stream_duration;
    const bool arm_alarm = accepted && principal.ok() && max_duration > absl::ZeroDuration();
    Actions actions;
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (!accepted) {
        final_status_ = absl::UnavailableError("server is shutting down");
      } else if (!principal.ok()) {
        LOG(INFO) << "Track stream refused: " << principal.status();
        final_status_ = principal.status();
      }
      if (arm_alarm) {
        alarm_armed_ = true;
        ++pins_;  // dropped by the alarm callback
      }
      actions = NextActionsLocked();
    }
    if (arm_alarm) {
      alarm_.Set(absl::ToChronoTime(absl::Now() + max_duration),
                 [this, max_duration](bool fired) { OnAlarm(fired, max_duration); });
      // Only now may MaybeFinish cancel it (a drain can reach us before Set
      // returns, and a Cancel before Set would be lost); Act checks again.
      std::lock_guard<std::mutex> lock(mu_);
      alarm_set_ = true;
    }
    Act(actions);
  }

  void OnReadDone(bool ok) override {
    Actions actions;
    v1::Frame frame;
    {
      std::lock_guard<std::mutex> lock(mu_);
      read_in_flight_ = false;
      if (finish_called_) return;  // a read that completed after Finish
      if (!ok) {
        // The client half-closed (or the stream broke): finish once every
        // frame read so far has been answered.
        reads_done_ = true;
        if (!final_status_.has_value()) final_status_ = absl::OkStatus();
        actions = NextActionsLocked();
      } else {
        ++pins_;  // HandleFrame works without the lock
        // No read starts until this frame is handled: frames are submitted in
        // the order read, and a half-close read meanwhile cannot end the
        // stream OK before HandleFrame has had its say (a closed session).
        handling_frame_ = true;
        frame = std::move(request_);
      }
    }
    if (ok) {
      HandleFrame(std::move(frame));
      std::lock_guard<std::mutex> lock(mu_);
      handling_frame_ = false;
      actions = NextActionsLocked();
      --pins_;
    }
    Act(actions);
  }

  void OnWriteDone(bool ok) override {
    Actions actions;
    {
      std::lock_guard<std::mutex> lock(mu_);
      write_in_flight_ = false;
      if (ok) ++answers_written_;
      if (!ok) {
        write_failed_ = true;
        answers_.clear();
        if (!final_status_.has_value()) {
          final_status_ = absl::CancelledError("the client went away (write failed)");
        }
      }
      actions = NextActionsLocked();
    }
    Act(actions);
  }

  void OnCancel() override {
    {
      std::lock_guard<std::mutex> lock(mu_);
      cancelled_ = true;
      answers_.clear();
      if (!final_status_.has_value()) final_status_ = absl::CancelledError("stream cancelled");
    }
    MaybeFinish();
  }

  void OnDone() override {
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

  void PinForDrain() override {
    std::lock_guard<std::mutex> lock(mu_);
    ++pins_;
  }

  void DrainAndUnpin() override {
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (!final_status_.has_value()) {
        final_status_ = absl::UnavailableError(
            "server is shutting down; frames already received were answered");
      }
      --pins_;
    }
    MaybeFinish();
  }

 private:
  struct Actions {
    bool read = false;
    bool write = false;
  };

  // Decides what to start next and takes a pin that Act() releases.
  Actions NextActionsLocked() {
    Actions a;
    if (!finish_called_) {
      if (!write_in_flight_ && !answers_.empty() && !cancelled_ && !write_failed_) {
        response_ = std::move(answers_.front());
        answers_.pop_front();
        write_in_flight_ = true;
        a.write = true;
      }
      const size_t in_window =
          static_cast<size_t>(frames_outstanding_) + answers_.size() + (write_in_flight_ ? 1 : 0);
      if (!read_in_flight_ && !handling_frame_ && !reads_done_ && !final_status_.has_value() &&
          !cancelled_ && in_window < static_cast<size_t>(window_)) {
        read_in_flight_ = true;
        a.read = true;
      }
    }
    ++pins_;
    return a;
  }

  void Act(const Actions& a) {
    if (a.write) StartWrite(&response_);
    if (a.read) StartRead(&request_);
    {
      std::lock_guard<std::mutex> lock(mu_);
      --pins_;
    }
    MaybeFinish();
  }

  bool CanFinishLocked() const {
    return final_status_.has_value() && !finish_called_ && pins_ == 0 && frames_outstanding_ == 0 &&
           !write_in_flight_ && (answers_.empty() || cancelled_ || write_failed_);
  }

  // From gRPC's executor: `fired` when the stream reached its maximum
  // duration, false when MaybeFinish cancelled the alarm.
  void OnAlarm(bool fired, absl::Duration max_duration) {
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (fired && !final_status_.has_value()) {
        final_status_ = absl::DeadlineExceededError(absl::StrCat(
            "the Track stream reached the server's maximum duration of ",
            absl::FormatDuration(max_duration),
            " (--max_stream_duration_s); the session is kept: resume it on a new stream"));
      }
      alarm_armed_ = false;  // nothing left to cancel
      --pins_;
    }
    MaybeFinish();
  }

  void MaybeFinish() {
    bool cancel_alarm = false;
    {
      std::lock_guard<std::mutex> lock(mu_);
      // The stream is ending for another reason: the alarm's pin must go.
      if (final_status_.has_value() && alarm_armed_ && alarm_set_ && !alarm_cancelled_) {
        alarm_cancelled_ = true;
        cancel_alarm = true;
      }
      if (!cancel_alarm && !CanFinishLocked()) return;
    }
    // Its callback (on another thread) drops the pin and calls us again.
    if (cancel_alarm) {
      alarm_.Cancel();
      return;
    }
    // After this nobody can pin us from outside; then decide for good.
    service_->UnregisterStream(this);
    grpc::Status status;
    std::string summary;
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (!CanFinishLocked()) return;
      finish_called_ = true;
      status = ToGrpcStatus(*final_status_);
      // Parsed by the end-to-end shutdown test: every frame read is answered.
      summary = absl::StrCat("Track stream of session ",
                             session_ != nullptr ? ShortId(session_->id()) : "-", " ends (",
                             final_status_->ToString(), "): ", frames_read_, " frames read, ",
                             answers_written_, " answered");
    }
    LOG(INFO) << summary;
    Finish(status);
  }

  // Ends the stream after the frames already read are answered.
  void FailStream(absl::Status status) {
    LOG(INFO) << "Track stream refused: " << status;
    std::lock_guard<std::mutex> lock(mu_);
    if (!final_status_.has_value()) final_status_ = std::move(status);
  }

  // Called with a pin held and without the lock; only one runs at a time
  // (no read starts while handling_frame_), so last_index_ needs no lock.
  void HandleFrame(v1::Frame frame) {
    std::shared_ptr<Session> session;
    {
      std::lock_guard<std::mutex> lock(mu_);
      session = session_;
    }
    if (session == nullptr) {
      if (frame.session_id().empty()) {
        return FailStream(
            absl::InvalidArgumentError("the first frame of a Track stream must carry session_id"));
      }
      absl::StatusOr<std::shared_ptr<Session>> found =
          service_->registry()->Get(frame.session_id());
      if (!found.ok()) {
        // Before Finish: final_status_ is set below, Finish comes later.
        return FailStream(
            service_->AnswerForMissingSession(frame.session_id(), found.status(), context_));
      }
      if (absl::Status s = VoService::CheckOwner(**found, principal_); !s.ok()) {
        return FailStream(s);
      }
      session = *std::move(found);
      session->AttachStream();
      std::lock_guard<std::mutex> lock(mu_);
      session_ = session;
    } else if (!frame.session_id().empty() && frame.session_id() != session->id()) {
      return FailStream(absl::InvalidArgumentError(
          absl::StrCat("frame ", frame.frame_index(), " names session '", frame.session_id(),
                       "' but this stream belongs to session '", session->id(), "'")));
    }
    if (session->closed()) {
      return FailStream(
          absl::NotFoundError(absl::StrCat("session '", session->id(), "' was closed")));
    }

    const uint64_t index = frame.frame_index();
    absl::Status precheck;
    if (last_index_.has_value() && index <= *last_index_) {
      precheck = absl::InvalidArgumentError(absl::StrCat(
          "frame index ", index, " does not increase (the previous frame of this stream was ",
          *last_index_, ")"));
    } else {
      last_index_ = index;
      const std::optional<uint64_t> last_processed = session->last_processed_index();
      // A replay is answered from the trajectory: its images are not looked at.
      if (!last_processed.has_value() || index > *last_processed) {
        precheck = PrecheckFrame(frame, session->config().input_size);
      }
    }
    {
      std::lock_guard<std::mutex> lock(mu_);
      ++frames_outstanding_;
      ++frames_read_;
    }
    session->Submit(std::move(frame), std::move(precheck),
                    [this](v1::PoseUpdate update) { OnFrameDone(std::move(update)); });
  }

  // From the session, on a worker thread, once per submitted frame, in order.
  void OnFrameDone(v1::PoseUpdate update) {
    Actions actions;
    {
      std::lock_guard<std::mutex> lock(mu_);
      --frames_outstanding_;
      if (!cancelled_ && !write_failed_) answers_.push_back(std::move(update));
      actions = NextActionsLocked();
    }
    Act(actions);
  }

  VoService* const service_;
  grpc::CallbackServerContext* const context_;  // gRPC's; valid until OnDone
  const int window_;
  const std::string principal_;         // of the caller (valid when authenticated)
  std::optional<uint64_t> last_index_;  // of this stream; see HandleFrame
  grpc::Alarm alarm_;                   // --max_stream_duration_s, when set

  std::mutex mu_;
  v1::Frame request_;                 // gRPC's between StartRead and OnReadDone
  v1::PoseUpdate response_;           // gRPC's between StartWrite and OnWriteDone
  std::shared_ptr<Session> session_;  // bound by the first frame
  std::deque<v1::PoseUpdate> answers_;
  std::optional<absl::Status> final_status_;
  int frames_outstanding_ = 0;  // submitted, not answered yet
  int64_t frames_read_ = 0;
  int64_t answers_written_ = 0;
  int pins_ = 0;
  bool read_in_flight_ = false;
  bool handling_frame_ = false;  // between OnReadDone(true) and HandleFrame's return
  bool write_in_flight_ = false;
  bool reads_done_ = false;
  bool cancelled_ = false;
  bool write_failed_ = false;
  bool finish_called_ = false;
  bool alarm_armed_ = false;      // holds a pin until its callback runs
  bool alarm_set_ = false;        // Set() has returned
  bool alarm_cancelled_ = false;  // Cancel() requested once
};

// ---------------------------------------------------------------------------
// WatchReactor: one per WatchSession stream. Reads the session's trajectory
// with a cursor, so a slow watcher falls behind and catches up without the
// server buffering anything per watcher. The session pins and notifies it
// after each new pose; the same pin/finish rules as TrackReactor apply.
class WatchReactor final : public grpc::ServerWriteReactor<v1::PoseUpdate>,
                           public DrainableStream,
                           public SessionWatcher {
 public:
  WatchReactor(VoService* service, grpc::CallbackServerContext* context,
               const absl::StatusOr<std::string>& principal, const v1::WatchSessionRequest& request)
      : service_(service) {
    service_->metrics()->StreamStarted(StreamKind::kWatch);
    absl::Status error;
    std::shared_ptr<Session> session;
    if (!service_->RegisterStream(this)) {
      error = absl::UnavailableError("server is shutting down");
    } else if (!principal.ok()) {
      error = principal.status();
    } else if (absl::StatusOr<std::shared_ptr<Session>> found =
                   service_->registry()->Get(request.session_id());
               !found.ok()) {
      error = service_->AnswerForMissingSession(request.session_id(), found.status(), context);
    } else if (absl::Status s = VoService::CheckOwner(**found, *principal); !s.ok()) {
      error = s;
    } else {
      session = *std::move(found);
    }
    Actions actions;
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (session != nullptr) {
        const std::optional<uint64_t> last = session->last_processed_index();
        live_from_ = last.has_value() ? *last + 1 : 0;
        next_index_ = request.has_from_frame() ? request.from_frame() : live_from_;
        session_ = session;
      } else {
        final_status_ = error;
      }
    }
    // Poses appended from here on notify us; ones appended before are
    // picked up by the cursor below.
    if (session != nullptr) session->AddWatcher(this);
    {
      std::lock_guard<std::mutex> lock(mu_);
      actions = NextActionsLocked();
    }
    Act(actions);
  }

  void OnWriteDone(bool ok) override {
    Actions actions;
    {
      std::lock_guard<std::mutex> lock(mu_);
      write_in_flight_ = false;
      if (!ok && !final_status_.has_value()) {
        final_status_ = absl::CancelledError("the watcher went away (write failed)");
      }
      actions = NextActionsLocked();
    }
    Act(actions);
  }

  void OnCancel() override {
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (!final_status_.has_value()) final_status_ = absl::CancelledError("watch cancelled");
    }
    MaybeFinish();
  }

  void OnDone() override {
    Unregister();
    service_->metrics()->StreamEnded(StreamKind::kWatch);
    delete this;
  }

  void PinForNotify() override {
    std::lock_guard<std::mutex> lock(mu_);
    ++pins_;
  }

  void NotifyAndUnpin() override {
    Actions actions;
    {
      std::lock_guard<std::mutex> lock(mu_);
      actions = NextActionsLocked();
      --pins_;
    }
    Act(actions);
  }

  void PinForDrain() override { PinForNotify(); }

  void DrainAndUnpin() override {
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (!final_status_.has_value()) {
        final_status_ = absl::UnavailableError("server is shutting down");
      }
      --pins_;
    }
    MaybeFinish();
  }

 private:
  struct Actions {
    bool write = false;
  };

  Actions NextActionsLocked() {
    Actions a;
    if (!finish_called_ && !write_in_flight_ && !final_status_.has_value() && session_ != nullptr) {
      // Lock order: our lock -> the trajectory's (a leaf) / the session's.
      std::optional<TrajectoryEntry> entry = session_->trajectory().FirstAtOrAfter(next_index_);
      if (entry.has_value()) {
        response_ = PoseUpdateFromEntry(*entry, /*replayed=*/entry->frame_index < live_from_);
        next_index_ = entry->frame_index + 1;
        write_in_flight_ = true;
        a.write = true;
      } else if (session_->closed()) {
        final_status_ = absl::OkStatus();  // everything sent; the session is gone
      }
    }
    ++pins_;
    return a;
  }

  void Act(const Actions& a) {
    if (a.write) StartWrite(&response_);
    {
      std::lock_guard<std::mutex> lock(mu_);
      --pins_;
    }
    MaybeFinish();
  }

  bool CanFinishLocked() const {
    return final_status_.has_value() && !finish_called_ && pins_ == 0 && !write_in_flight_;
  }

  // After it returns neither the service nor the session can pin us.
  void Unregister() {
    service_->UnregisterStream(this);
    std::shared_ptr<Session> session;
    {
      std::lock_guard<std::mutex> lock(mu_);
      session = session_;
    }
    if (session != nullptr) session->RemoveWatcher(this);
  }

  void MaybeFinish() {
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (!CanFinishLocked()) return;
    }
    Unregister();
    grpc::Status status;
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (!CanFinishLocked()) return;
      finish_called_ = true;
      status = ToGrpcStatus(*final_status_);
    }
    Finish(status);
  }

  VoService* const service_;

  std::mutex mu_;
  v1::PoseUpdate response_;
  std::shared_ptr<Session> session_;
  uint64_t next_index_ = 0;  // cursor: the next frame index to send
  uint64_t live_from_ = 0;   // poses below this index are history (replayed)
  std::optional<absl::Status> final_status_;
  int pins_ = 0;
  bool write_in_flight_ = false;
  bool finish_called_ = false;
};

}  // namespace

// ---------------------------------------------------------------------------
// VoService

VoService::VoService(VoServiceOptions options, SessionRegistry* registry, WorkerPool* pool,
                     Metrics* metrics)
    : options_(std::move(options)), registry_(registry), pool_(pool), metrics_(metrics) {}

VoService::~VoService() = default;

absl::StatusOr<std::string> VoService::Authenticate(
    const grpc::CallbackServerContext& context) const {
  if (options_.tokens == nullptr) return std::string(kAnonymousPrincipal);
  const auto& metadata = context.client_metadata();
  // Exactly one header: with two, which one counts would be up to whoever
  // reads them, and a proxy might check a different one than we do.
  const auto [begin, end] = metadata.equal_range("authorization");
  if (begin == end) {
    return absl::UnauthenticatedError(
        "this server requires 'authorization: Bearer <token>' metadata "
        "(vo_client --auth_token_file)");
  }
  if (std::next(begin) != end) {
    return absl::UnauthenticatedError("more than one authorization metadata entry");
  }
  return options_.tokens->Authenticate(
      absl::string_view(begin->second.data(), begin->second.size()));
}

absl::Status VoService::AnswerForMissingSession(absl::string_view id, const absl::Status& not_found,
                                                grpc::CallbackServerContext* context) const {
  if (not_found.code() != absl::StatusCode::kNotFound) return not_found;
  const ReplicaMap::Owner owner = options_.replicas.OwnerOf(id);
  switch (owner.kind) {
    case ReplicaMap::Owner::Kind::kSelf:
      return not_found;
    case ReplicaMap::Owner::Kind::kUnknownTag:
      return absl::NotFoundError(absl::StrCat(
          "unknown session id '", id, "': its replica tag ", owner.tag,
          " is neither this replica's (",
          options_.replicas.self_tag().empty() ? std::string("none") : options_.replicas.self_tag(),
          ") nor one of --peer_addresses; the owner may have been replaced"));
    case ReplicaMap::Owner::Kind::kPeer:
      break;
  }
  if (context != nullptr) context->AddTrailingMetadata(kOwnerMetadataKey, owner.address);
  VLOG(1) << "session " << ShortId(std::string(id)) << " belongs to replica " << owner.tag << " at "
          << owner.address << ": redirecting";
  return absl::UnavailableError(absl::StrCat(
      "session is owned by replica ", owner.tag, " at ", owner.address, ", not by this one (",
      options_.replicas.self_address(), "); reconnect to ", owner.address,
      " (its address is in trailing metadata '", kOwnerMetadataKey, "')"));
}

absl::Status VoService::CheckOwner(const Session& session, absl::string_view principal) {
  if (session.config().principal == principal) return absl::OkStatus();
  // Said outright rather than NOT_FOUND: ids are 128 random bits, so naming
  // one proves the caller was given it, and the code tells them why.
  return absl::PermissionDeniedError(
      absl::StrCat("session '", session.id(), "' belongs to another principal"));
}

bool VoService::RegisterStream(DrainableStream* stream) {
  std::lock_guard<std::mutex> lock(streams_mu_);
  if (draining_) return false;
  streams_.insert(stream);
  return true;
}

void VoService::UnregisterStream(DrainableStream* stream) {
  std::lock_guard<std::mutex> lock(streams_mu_);
  if (streams_.erase(stream) != 0 && streams_.empty()) streams_cv_.notify_all();
}

bool VoService::WaitForStreamsToEnd(absl::Time deadline) {
  std::unique_lock<std::mutex> lock(streams_mu_);
  return streams_cv_.wait_until(lock, absl::ToChronoTime(deadline),
                                [this] { return streams_.empty(); });
}

void VoService::StartDraining() {
  std::vector<DrainableStream*> pinned;
  {
    std::lock_guard<std::mutex> lock(streams_mu_);
    draining_ = true;
    pinned.assign(streams_.begin(), streams_.end());
    for (DrainableStream* s : pinned) s->PinForDrain();
  }
  LOG(INFO) << "draining " << pinned.size() << " open stream(s)";
  for (DrainableStream* s : pinned) s->DrainAndUnpin();
}

grpc::ServerUnaryReactor* VoService::CreateSession(grpc::CallbackServerContext* context,
                                                   const v1::CreateSessionRequest* request,
                                                   v1::CreateSessionResponse* response) {
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
  absl::StatusOr<std::string> principal = Authenticate(*context);
  if (!principal.ok()) {
    LOG(INFO) << "CreateSession refused: " << principal.status();
    metrics_->SessionCreateFailed(principal.status().code());
    reactor->Finish(ToGrpcStatus(principal.status()));
    return reactor;
  }
  if (absl::Status quick = registry_->CheckCapacity(*principal); !quick.ok()) {
    metrics_->SessionCreateFailed(quick.code());
    reactor->Finish(ToGrpcStatus(quick));
    return reactor;
  }
  // Rectification maps and the engine take milliseconds to build: not on a
  // gRPC callback thread.
  pool_->Post([this, request, response, reactor, principal = *std::move(principal)] {
    absl::Status status = CreateSessionOnWorker(*request, principal, response);
    if (!status.ok()) {
      metrics_->SessionCreateFailed(status.code());
      LOG(INFO) << "CreateSession refused: " << status;
    }
    reactor->Finish(ToGrpcStatus(status));
  });
  return reactor;
}

absl::StatusOr<std::shared_ptr<Session>> VoService::BuildSession(
    const v1::CreateSessionRequest& request, const std::string& principal, const std::string& id) {
  SessionConfig config;
  config.principal = principal;
  if (request.label().size() > kMaxLabelBytes) {
    return absl::InvalidArgumentError(absl::StrCat("label has ", request.label().size(),
                                                   " bytes, at most ", kMaxLabelBytes, " allowed"));
  }
  config.label = request.label();

  // Before anything is allocated for the images: a raw calibration's
  // rectification maps are four float images of this size.
  const auto check_pixels = [this](cv::Size size) -> absl::Status {
    const int64_t pixels = static_cast<int64_t>(size.width) * size.height;
    if (pixels > options_.limits.max_image_pixels) {
      return absl::InvalidArgumentError(
          absl::StrCat("images of ", size.width, "x", size.height, " have ", pixels,
                       " pixels, the server allows at most ", options_.limits.max_image_pixels,
                       " (--max_image_pixels)"));
    }
    return absl::OkStatus();
  };
  const v1::Calibration& calibration = request.calibration();
  switch (calibration.model_case()) {
    case v1::Calibration::kRectified: {
      absl::StatusOr<StereoRig> rig = wire::RigFromProto(calibration.rectified());
      if (!rig.ok()) return rig.status();
      if (absl::Status s = check_pixels(rig->image_size); !s.ok()) return s;
      config.rig = *rig;
      config.input_size = rig->image_size;
      break;
    }
    case v1::Calibration::kRaw: {
      absl::StatusOr<RawStereoCalibration> raw = wire::RawCalibrationFromProto(calibration.raw());
      if (!raw.ok()) return raw.status();
      if (absl::Status s = check_pixels(raw->image_size); !s.ok()) return s;
      absl::StatusOr<StereoRectifier> rectifier = StereoRectifier::Create(*raw);
      if (!rectifier.ok()) {
        return absl::InvalidArgumentError(
            absl::StrCat("calibration.raw: ", rectifier.status().message()));
      }
      config.rig = rectifier->rig();
      config.input_size = raw->image_size;
      config.rectifier = *std::move(rectifier);
      break;
    }
    default:
      return absl::InvalidArgumentError("calibration is not set (rectified or raw)");
  }

  StereoOdometryOptions engine_options = options_.engine_defaults;
  if (absl::Status s = wire::ApplyOptionsProto(request.options(), &engine_options); !s.ok())
    return s;
  engine_options.num_threads = options_.engine_defaults.num_threads;
  if (absl::Status s = engine_options.Validate(); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("options: ", s.message()));
  }
  config.options = engine_options;

  Rigid3d world_from_cam0;
  if (request.has_world_from_cam0()) {
    absl::StatusOr<Rigid3d> pose =
        wire::Rigid3FromProto(request.world_from_cam0(), "world_from_cam0");
    if (!pose.ok()) return pose.status();
    world_from_cam0 = *pose;
  }

  absl::StatusOr<std::unique_ptr<StereoOdometry>> engine =
      StereoOdometry::Create(config.rig, engine_options, world_from_cam0);
  if (!engine.ok()) return engine.status();
  return std::make_shared<Session>(id, std::move(config), *std::move(engine), pool_, metrics_,
                                   options_.clock);
}

absl::Status VoService::CreateSessionOnWorker(const v1::CreateSessionRequest& request,
                                              const std::string& principal,
                                              v1::CreateSessionResponse* response) {
  absl::StatusOr<std::string> id = registry_->NewSessionId();
  if (!id.ok()) return id.status();
  absl::StatusOr<std::shared_ptr<Session>> built = BuildSession(request, principal, *id);
  if (!built.ok()) return built.status();
  std::shared_ptr<Session> session = *std::move(built);
  const StereoOdometryOptions& engine_options = session->config().options;
  if (options_.checkpoints != nullptr) {
    if (absl::Status s = options_.checkpoints->AddSession(*id, principal, request); !s.ok()) {
      LOG(ERROR) << "cannot checkpoint a new session: " << s;
      return absl::UnavailableError(
          absl::StrCat("the server cannot write its checkpoint folder: ", s.message()));
    }
    session->EnableCheckpoints(options_.checkpoints);
  }
  if (absl::Status s = registry_->Insert(session); !s.ok()) {
    if (options_.checkpoints != nullptr) options_.checkpoints->RemoveSession(*id);
    return s;
  }

  response->set_session_id(*id);
  wire::OptionsToProto(engine_options, response->mutable_resolved_options());
  wire::RigToProto(session->config().rig, response->mutable_rectified_calibration());
  v1::ServerLimits* limits = response->mutable_limits();
  limits->set_max_frames_in_flight(
      static_cast<uint32_t>(std::max(1, options_.limits.max_frames_in_flight)));
  limits->set_max_image_pixels(static_cast<uint64_t>(options_.limits.max_image_pixels));
  limits->set_max_message_bytes(static_cast<uint64_t>(options_.limits.max_message_bytes));
  limits->set_session_idle_timeout_s(static_cast<uint32_t>(options_.limits.session_idle_timeout_s));
  LOG(INFO) << "session " << ShortId(*id) << " created: " << session->config().input_size.width
            << "x" << session->config().input_size.height
            << (session->config().rectifier.has_value() ? " raw" : " rectified")
            << (session->config().label.empty() ? "" : ", label '" + session->config().label + "'")
            << (principal.empty() ? "" : ", principal '" + principal + "'");
  return absl::OkStatus();
}

int VoService::RestoreCheckpoints() {
  if (options_.checkpoints == nullptr) return 0;
  int restored = 0;
  for (auto& stored : options_.checkpoints->LoadAll()) {
    if (!stored.ok()) {
      LOG(ERROR) << "not continued: " << stored.status();
      continue;
    }
    auto fail = [&](const absl::Status& s) {
      LOG(ERROR) << "checkpointed session " << ShortId(stored->id) << " not continued: " << s;
    };
    absl::StatusOr<std::shared_ptr<Session>> session =
        BuildSession(stored->request, stored->principal, stored->id);
    if (!session.ok()) {
      fail(session.status());
      continue;
    }
    if (absl::Status s = (*session)->RestoreCheckpoint(stored->trajectory, stored->engine_state);
        !s.ok()) {
      fail(s);
      continue;
    }
    (*session)->EnableCheckpoints(options_.checkpoints);
    if (absl::Status s = registry_->Insert(*session); !s.ok()) {
      fail(s);
      continue;
    }
    LOG(INFO) << "session " << ShortId(stored->id) << " continued from its checkpoint at "
              << stored->trajectory.size() << " frames";
    ++restored;
  }
  return restored;
}

grpc::ServerBidiReactor<v1::Frame, v1::PoseUpdate>* VoService::Track(
    grpc::CallbackServerContext* context) {
  return new TrackReactor(this, context, Authenticate(*context));
}

grpc::ServerWriteReactor<v1::PoseUpdate>* VoService::WatchSession(
    grpc::CallbackServerContext* context, const v1::WatchSessionRequest* request) {
  return new WatchReactor(this, context, Authenticate(*context), *request);
}

grpc::ServerUnaryReactor* VoService::GetTrajectory(grpc::CallbackServerContext* context,
                                                   const v1::GetTrajectoryRequest* request,
                                                   v1::GetTrajectoryResponse* response) {
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
  absl::StatusOr<std::string> principal = Authenticate(*context);
  if (!principal.ok()) {
    reactor->Finish(ToGrpcStatus(principal.status()));
    return reactor;
  }
  absl::StatusOr<std::shared_ptr<Session>> session = registry_->Get(request->session_id());
  if (!session.ok()) {
    reactor->Finish(
        ToGrpcStatus(AnswerForMissingSession(request->session_id(), session.status(), context)));
    return reactor;
  }
  if (absl::Status s = CheckOwner(**session, *principal); !s.ok()) {
    reactor->Finish(ToGrpcStatus(s));
    return reactor;
  }
  std::optional<TrajectoryFormat> format;
  switch (request->text_format()) {
    case v1::TRAJECTORY_FORMAT_UNSPECIFIED:
      break;
    case v1::TRAJECTORY_FORMAT_KITTI:
      format = TrajectoryFormat::kKitti;
      break;
    case v1::TRAJECTORY_FORMAT_TUM:
      format = TrajectoryFormat::kTum;
      break;
    default:
      reactor->Finish(ToGrpcStatus(absl::InvalidArgumentError(absl::StrCat(
          "text_format has unknown value ", static_cast<int>(request->text_format())))));
      return reactor;
  }
  // Thousands of poses to copy and format: on the pool.
  pool_->Post([session = *std::move(session), format, response, reactor] {
    const std::vector<TrajectoryEntry> entries = session->trajectory().Snapshot();
    Trajectory text_poses;
    for (const TrajectoryEntry& e : entries) {
      *response->add_poses() = PoseUpdateFromEntry(e, /*replayed=*/false);
      if (format.has_value()) {
        text_poses.push_back(StampedPose{e.result.timestamp_ns * 1e-9, e.result.world_from_cam});
      }
    }
    if (format.has_value()) response->set_text(FormatTrajectory(text_poses, *format));
    reactor->Finish(grpc::Status::OK);
  });
  return reactor;
}

grpc::ServerUnaryReactor* VoService::ListSessions(grpc::CallbackServerContext* context,
                                                  const v1::ListSessionsRequest* /*request*/,
                                                  v1::ListSessionsResponse* response) {
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
  absl::StatusOr<std::string> principal = Authenticate(*context);
  if (!principal.ok()) {
    reactor->Finish(ToGrpcStatus(principal.status()));
    return reactor;
  }
  for (const std::shared_ptr<Session>& session : registry_->ListOwnedBy(*principal)) {
    SessionInfoToProto(session->Info(), response->add_sessions());
  }
  reactor->Finish(grpc::Status::OK);
  return reactor;
}

grpc::ServerUnaryReactor* VoService::CloseSession(grpc::CallbackServerContext* context,
                                                  const v1::CloseSessionRequest* request,
                                                  v1::CloseSessionResponse* response) {
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
  absl::StatusOr<std::string> principal = Authenticate(*context);
  if (!principal.ok()) {
    reactor->Finish(ToGrpcStatus(principal.status()));
    return reactor;
  }
  // Owner check before removing: owners never change, so a session found
  // here and owned by the caller is still theirs when Remove runs.
  if (absl::StatusOr<std::shared_ptr<Session>> found = registry_->Get(request->session_id());
      found.ok()) {
    if (absl::Status s = CheckOwner(**found, *principal); !s.ok()) {
      reactor->Finish(ToGrpcStatus(s));
      return reactor;
    }
  }
  absl::StatusOr<std::shared_ptr<Session>> session = registry_->Remove(request->session_id());
  if (!session.ok()) {
    reactor->Finish(
        ToGrpcStatus(AnswerForMissingSession(request->session_id(), session.status(), context)));
    return reactor;
  }
  SessionInfoToProto((*session)->Info(), response->mutable_session());
  reactor->Finish(grpc::Status::OK);
  return reactor;
}

}  // namespace vo::server
