#include "session.h"

#include <glog/logging.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <exception>
#include <utility>

#include "absl/strings/str_cat.h"
#include "checkpoint_store.h"

namespace vo::server {
namespace {

using SteadyClock = std::chrono::steady_clock;

double MsBetween(SteadyClock::time_point a, SteadyClock::time_point b) {
  return std::chrono::duration<double, std::milli>(b - a).count();
}

bool IndexLess(const TrajectoryEntry& e, uint64_t index) { return e.frame_index < index; }

}  // namespace

// ---------------------------------------------------------------------------
// TrajectoryStore

void TrajectoryStore::Append(TrajectoryEntry entry) {
  std::lock_guard<std::mutex> lock(mu_);
  DCHECK(entries_.empty() || entries_.back().frame_index < entry.frame_index);
  entries_.push_back(std::move(entry));
}

std::optional<TrajectoryEntry> TrajectoryStore::Find(uint64_t frame_index) const {
  std::lock_guard<std::mutex> lock(mu_);
  auto it = std::lower_bound(entries_.begin(), entries_.end(), frame_index, IndexLess);
  if (it == entries_.end() || it->frame_index != frame_index) return std::nullopt;
  return *it;
}

std::optional<TrajectoryEntry> TrajectoryStore::FirstAtOrAfter(uint64_t frame_index) const {
  std::lock_guard<std::mutex> lock(mu_);
  auto it = std::lower_bound(entries_.begin(), entries_.end(), frame_index, IndexLess);
  if (it == entries_.end()) return std::nullopt;
  return *it;
}

std::vector<TrajectoryEntry> TrajectoryStore::Snapshot() const {
  std::lock_guard<std::mutex> lock(mu_);
  return entries_;
}

size_t TrajectoryStore::size() const {
  std::lock_guard<std::mutex> lock(mu_);
  return entries_.size();
}

// ---------------------------------------------------------------------------
// Session

struct Session::PendingFrame {
  uint64_t index = 0;
  int64_t timestamp_ns = 0;
  SteadyClock::time_point received;
  FrameDone done;
  // Written before `ready` is set (under mu_), read after it is seen.
  bool ready = false;
  absl::Status rejection;  // from the stream: the answer, replay or not
  absl::Status decode_status;
  IncomingFrame incoming;  // the encoded frame, until decoded
  StereoFrame frame;       // decoded and rectified
  double decode_ms = 0.0;
};

Session::Session(std::string id, SessionConfig config, std::unique_ptr<StereoOdometry> engine,
                 WorkerPool* pool, Metrics* metrics, Clock clock)
    : id_(std::move(id)),
      config_(std::move(config)),
      pool_(pool),
      metrics_(metrics),
      clock_(std::move(clock)),
      create_time_(clock_()),
      engine_(std::move(engine)),
      last_activity_(create_time_) {}

namespace {
std::atomic<uint64_t> g_sessions_destroyed{0};
}  // namespace

Session::~Session() {
  g_sessions_destroyed.fetch_add(1, std::memory_order_relaxed);
  VLOG(1) << "session " << ShortSessionId(id_) << " freed";
}

uint64_t Session::num_destroyed() { return g_sessions_destroyed.load(std::memory_order_relaxed); }

void Session::Submit(IncomingFrame frame, absl::Status rejection, FrameDone done) {
  auto pending = std::make_shared<PendingFrame>();
  pending->index = frame.index;
  pending->timestamp_ns = frame.timestamp_ns;
  pending->received = SteadyClock::now();
  pending->done = std::move(done);
  bool decode = false;
  bool drain = false;
  {
    std::lock_guard<std::mutex> lock(mu_);
    last_activity_ = clock_();
    if (!rejection.ok()) {
      pending->rejection = std::move(rejection);
      pending->ready = true;
    } else if (IsReplayLocked(pending->index)) {
      pending->ready = true;  // nothing to decode
    } else {
      pending->incoming = std::move(frame);
      decode = true;
    }
    queue_.push_back(pending);
    drain = ShouldScheduleDrainLocked();
  }
  std::shared_ptr<Session> self = shared_from_this();
  if (decode) pool_->Post([self, pending] { self->Decode(pending); });
  if (drain) pool_->Post([self] { self->DrainOne(); });
}

void Session::Decode(const std::shared_ptr<PendingFrame>& pending) {
  const SteadyClock::time_point start = SteadyClock::now();
  absl::StatusOr<StereoFrame> decoded = absl::InternalError("not decoded");
  try {
    decoded = pending->incoming.decode(config_.input_size);
    if (decoded.ok() && config_.rectifier.has_value()) {
      cv::Mat left, right;
      absl::Status s = config_.rectifier->Rectify(decoded->left, decoded->right, &left, &right);
      if (s.ok()) {
        decoded->left = std::move(left);
        decoded->right = std::move(right);
      } else {
        decoded = s;
      }
    }
  } catch (const std::exception& e) {
    // Decoding is wire data: never let it take the server down.
    decoded = absl::InvalidArgumentError(absl::StrCat("frame could not be decoded: ", e.what()));
  }
  pending->incoming = IncomingFrame();  // free the encoded bytes now
  if (decoded.ok()) {
    pending->frame = *std::move(decoded);
  } else {
    pending->decode_status = decoded.status();
  }
  pending->decode_ms = MsBetween(start, SteadyClock::now());
  bool drain = false;
  {
    std::lock_guard<std::mutex> lock(mu_);
    pending->ready = true;
    drain = ShouldScheduleDrainLocked();
  }
  if (drain) pool_->Post([self = shared_from_this()] { self->DrainOne(); });
}

bool Session::ShouldScheduleDrainLocked() {
  if (drain_scheduled_ || queue_.empty() || !queue_.front()->ready) return false;
  drain_scheduled_ = true;
  return true;
}

void Session::DrainOne() {
  std::shared_ptr<PendingFrame> pending;
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (queue_.empty() || !queue_.front()->ready) {
      drain_scheduled_ = false;
      return;
    }
    pending = std::move(queue_.front());
    queue_.pop_front();
  }
  FrameAnswer answer = Process(*pending);
  FrameDone done = std::move(pending->done);
  pending.reset();
  // The next frame is not started before this answer is handed over, so
  // answers leave in submission order.
  done(std::move(answer));
  bool more = false;
  {
    std::lock_guard<std::mutex> lock(mu_);
    more = !queue_.empty() && queue_.front()->ready;
    if (!more) drain_scheduled_ = false;
  }
  // Re-post rather than loop: sessions sharing the pool take turns.
  if (more) pool_->Post([self = shared_from_this()] { self->DrainOne(); });
}

bool Session::IsReplayLocked(uint64_t index) const {
  return last_processed_.has_value() && index <= *last_processed_;
}

FrameAnswer Session::Reject(const PendingFrame& pending, const absl::Status& status) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    ++frames_rejected_;
  }
  metrics_->FrameRejected(status.code());
  VLOG(1) << "session " << ShortSessionId(id_) << " frame " << pending.index
          << " rejected: " << status;
  FrameAnswer answer;
  answer.frame_index = pending.index;
  answer.timestamp_ns = pending.timestamp_ns;
  answer.status = status;
  return answer;
}

FrameAnswer Session::Replay(const PendingFrame& pending, uint64_t last) {
  std::optional<TrajectoryEntry> entry = trajectory_.Find(pending.index);
  if (!entry.has_value()) {
    return Reject(pending, absl::FailedPreconditionError(absl::StrCat(
                               "frame ", pending.index,
                               " was not processed by this session (it was skipped or "
                               "rejected) and cannot be replayed; new frames need an index above ",
                               last)));
  }
  {
    std::lock_guard<std::mutex> lock(mu_);
    ++frames_replayed_;
  }
  metrics_->FrameReplayed();
  FrameAnswer answer;
  answer.frame_index = pending.index;
  answer.timestamp_ns = pending.timestamp_ns;
  answer.entry = *std::move(entry);
  answer.replayed = true;
  return answer;
}

FrameAnswer Session::Process(PendingFrame& pending) {
  const SteadyClock::time_point start = SteadyClock::now();
  const double queue_ms = std::max(0.0, MsBetween(pending.received, start) - pending.decode_ms);
  metrics_->ObserveStageMs(Stage::kQueue, queue_ms);
  if (!pending.rejection.ok()) return Reject(pending, pending.rejection);

  std::optional<uint64_t> replay_below;
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (IsReplayLocked(pending.index)) replay_below = last_processed_;
  }
  if (replay_below.has_value()) return Replay(pending, *replay_below);
  if (!pending.decode_status.ok()) return Reject(pending, pending.decode_status);
  metrics_->ObserveStageMs(Stage::kDecode, pending.decode_ms);

  absl::StatusOr<TrackResult> result = absl::InternalError("not tracked");
  try {
    result = engine_->Track(pending.frame);
  } catch (const std::exception& e) {
    // The engine should not throw; if it does, only this frame fails.
    LOG(ERROR) << "session " << ShortSessionId(id_) << ": engine threw on frame " << pending.index
               << ": " << e.what();
    result = absl::InternalError(absl::StrCat("engine failed on this frame: ", e.what()));
  }
  pending.frame = StereoFrame();  // free the images
  if (!result.ok()) return Reject(pending, result.status());

  TrajectoryEntry entry;
  entry.frame_index = pending.index;
  entry.result = *std::move(result);
  entry.timings.queue_ms = queue_ms;
  entry.timings.decode_ms = pending.decode_ms;
  entry.timings.total_ms = MsBetween(pending.received, SteadyClock::now());
  const StageTimings& t = entry.result.timings;
  metrics_->ObserveStageMs(Stage::kPyramid, t.pyramid_ms);
  metrics_->ObserveStageMs(Stage::kDetect, t.detect_ms);
  metrics_->ObserveStageMs(Stage::kStereo, t.stereo_ms);
  metrics_->ObserveStageMs(Stage::kTemporal, t.temporal_ms);
  metrics_->ObserveStageMs(Stage::kMotion, t.motion_ms);
  if (t.dense_ms > 0.0) metrics_->ObserveStageMs(Stage::kDense, t.dense_ms);
  metrics_->ObserveStageMs(Stage::kTrack, t.total_ms);
  metrics_->ObserveStageMs(Stage::kServerTotal, entry.timings.total_ms);
  metrics_->FrameProcessed(entry.result.state);

  const TrackingState state = entry.result.state;
  if (checkpoints_ != nullptr) {
    // Before the answer: a client never holds a pose a restarted server
    // would not know. A failed write costs the checkpoint, not the frame.
    engine_->SaveState(&checkpoint_buffer_);
    if (absl::Status s = checkpoints_->SaveFrame(id_, entry, checkpoint_buffer_); !s.ok()) {
      LOG_EVERY_N(WARNING, 100) << "session " << ShortSessionId(id_)
                                << ": checkpoint not written: " << s;
    }
  }
  FrameAnswer answer;
  answer.frame_index = pending.index;
  answer.timestamp_ns = pending.timestamp_ns;
  answer.entry = entry;
  trajectory_.Append(std::move(entry));
  {
    std::lock_guard<std::mutex> lock(mu_);
    last_processed_ = pending.index;
    last_state_ = state;
    ++frames_processed_;
  }
  NotifyWatchers();
  return answer;
}

void Session::AttachStream() {
  std::lock_guard<std::mutex> lock(mu_);
  ++num_streams_;
  last_activity_ = clock_();
}

void Session::DetachStream() {
  std::lock_guard<std::mutex> lock(mu_);
  --num_streams_;
  last_activity_ = clock_();
}

void Session::AddWatcher(SessionWatcher* watcher) {
  std::lock_guard<std::mutex> lock(watchers_mu_);
  watchers_.push_back(watcher);
}

void Session::RemoveWatcher(SessionWatcher* watcher) {
  std::lock_guard<std::mutex> lock(watchers_mu_);
  watchers_.erase(std::remove(watchers_.begin(), watchers_.end(), watcher), watchers_.end());
}

void Session::NotifyWatchers() {
  std::vector<SessionWatcher*> pinned;
  {
    std::lock_guard<std::mutex> lock(watchers_mu_);
    pinned = watchers_;
    for (SessionWatcher* w : pinned) w->PinForNotify();
  }
  for (SessionWatcher* w : pinned) w->NotifyAndUnpin();
}

void Session::Close() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (closed_) return;
    closed_ = true;
  }
  // A closed session is never continued. (A frame still queued may write
  // its checkpoint after this; SaveFrame then finds no session and fails.)
  if (checkpoints_ != nullptr) checkpoints_->RemoveSession(id_);
  NotifyWatchers();
}

void Session::EnableCheckpoints(CheckpointStore* store) { checkpoints_ = store; }

absl::Status Session::RestoreCheckpoint(const std::vector<TrajectoryEntry>& trajectory,
                                        const std::string& engine_state) {
  if (!engine_state.empty()) {
    if (absl::Status s = engine_->RestoreState(engine_state); !s.ok()) return s;
  }
  for (const TrajectoryEntry& entry : trajectory) trajectory_.Append(entry);
  std::lock_guard<std::mutex> lock(mu_);
  if (!trajectory.empty()) {
    last_processed_ = trajectory.back().frame_index;
    last_state_ = trajectory.back().result.state;
    frames_processed_ = trajectory.size();
  }
  return absl::OkStatus();
}

bool Session::closed() const {
  std::lock_guard<std::mutex> lock(mu_);
  return closed_;
}

std::optional<uint64_t> Session::last_processed_index() const {
  std::lock_guard<std::mutex> lock(mu_);
  return last_processed_;
}

bool Session::IsIdle(absl::Time now, absl::Duration timeout) const {
  std::lock_guard<std::mutex> lock(mu_);
  return num_streams_ == 0 && queue_.empty() && !drain_scheduled_ &&
         now - last_activity_ >= timeout;
}

SessionInfo Session::Info() const {
  SessionInfo info;
  info.id = id_;
  info.label = config_.label;
  info.rig = config_.rig;
  info.create_time = create_time_;
  {
    std::lock_guard<std::mutex> lock(mu_);
    info.frames_processed = frames_processed_;
    info.frames_replayed = frames_replayed_;
    info.frames_rejected = frames_rejected_;
    info.last_frame_index = last_processed_;
    info.state = last_state_;
    info.last_activity_time = last_activity_;
    info.num_track_streams = num_streams_;
  }
  {
    std::lock_guard<std::mutex> lock(watchers_mu_);
    info.num_watchers = static_cast<int>(watchers_.size());
  }
  return info;
}

}  // namespace vo::server
