#ifndef VO_SERVER_SRC_SESSION_H_
#define VO_SERVER_SRC_SESSION_H_

#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <opencv2/core.hpp>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/time/time.h"
#include "metrics.h"
#include "types.h"
#include "vo/core/options.h"
#include "vo/core/stereo_odometry.h"
#include "vo/core/stereo_rig.h"
#include "worker_pool.h"

namespace vo::server {

class CheckpointStore;

// The processed frames of a session, in frame-index order. Append-only and
// thread-safe; its lock is a leaf (nothing is called while it is held), so
// any other lock may be held while reading it.
class TrajectoryStore {
 public:
  // `entry.frame_index` must exceed every stored index (the session only
  // appends in order).
  void Append(TrajectoryEntry entry);
  std::optional<TrajectoryEntry> Find(uint64_t frame_index) const;
  // The first entry with frame_index >= `frame_index`.
  std::optional<TrajectoryEntry> FirstAtOrAfter(uint64_t frame_index) const;
  std::vector<TrajectoryEntry> Snapshot() const;
  size_t size() const;

 private:
  mutable std::mutex mu_;
  std::vector<TrajectoryEntry> entries_;
};

// A WatchSession stream, as the session sees it. The session pins a watcher
// while it holds its watcher lock (so the watcher cannot finish meanwhile),
// then notifies it without any session lock.
class SessionWatcher {
 public:
  // Called with the session's watcher lock held: may only take the
  // watcher's own lock.
  virtual void PinForNotify() = 0;
  // Called after PinForNotify() with no session lock held: look for new
  // poses (or the session's end) and release the pin.
  virtual void NotifyAndUnpin() = 0;

 protected:
  ~SessionWatcher() = default;
};

// What CreateSession resolved for a session.
struct SessionConfig {
  // Who created the session (kAnonymousPrincipal with auth off); only that
  // principal may track, watch, read or close it.
  std::string principal;
  std::string label;
  StereoRig rig;  // the rectified rig the engine runs on
  // Set for a raw calibration: every frame is rectified before tracking.
  std::optional<StereoRectifier> rectifier;
  cv::Size input_size;  // size of the images on the wire (raw or rectified)
  StereoOdometryOptions options;
};

// One odometry session: a core engine plus the trajectory it produced.
//
// Frames are submitted in arrival order (from any number of Track streams)
// and answered in that order, exactly once each, on worker threads. Each
// frame is decoded on the pool as soon as it arrives (frames of one session
// decode in parallel), then tracked strictly one at a time, in order, so the
// engine is only ever called from one thread at a time.
//
// A frame whose index is at or below the last processed frame is a replay:
// it is answered from the trajectory and never reaches the engine again, and
// its images are not looked at. The session alone decides this (callers
// submit every frame): a frame already known to be a replay is not decoded,
// and the decision is made again when the frame reaches the head of the
// queue, so a resend that overtakes the original (still queued from a
// broken stream) is also answered as a replay.
//
// Thread-safe. Owned by shared_ptr: the registry, open streams and queued
// work each hold a reference, so a closed or evicted session lives until its
// last frame is answered.
class Session : public std::enable_shared_from_this<Session> {
 public:
  // Called exactly once per submitted frame, on a worker thread, in
  // submission order, with no session lock held.
  using FrameDone = std::function<void(FrameAnswer)>;

  // `pool` and `metrics` must outlive the session's queued work.
  Session(std::string id, SessionConfig config, std::unique_ptr<StereoOdometry> engine,
          WorkerPool* pool, Metrics* metrics, Clock clock);
  ~Session();

  const std::string& id() const { return id_; }
  const SessionConfig& config() const { return config_; }
  const TrajectoryStore& trajectory() const { return trajectory_; }

  // From now on every processed frame and the engine state after it go to
  // `store` (which must hold this session: CheckpointStore::AddSession or
  // LoadAll) before the frame is answered; Close() removes the session
  // from it. Call before the first Submit.
  void EnableCheckpoints(CheckpointStore* store);
  // A session continued from its checkpoint (server restart): the engine
  // state after the last stored frame and the stored trajectory. Call
  // before the first Submit. InvalidArgument when the state does not fit.
  absl::Status RestoreCheckpoint(const std::vector<TrajectoryEntry>& trajectory,
                                 const std::string& engine_state);

  // Queues a frame. A non-OK `rejection` (the stream found the frame out of
  // order) is the frame's answer, replay or not; it is still answered in
  // order.
  void Submit(IncomingFrame frame, absl::Status rejection, FrameDone done);

  // Open Track streams; a session with one is never idle.
  void AttachStream();
  void DetachStream();

  void AddWatcher(SessionWatcher* watcher);
  void RemoveWatcher(SessionWatcher* watcher);

  // Marks the session closed (CloseSession or eviction) and wakes watchers.
  // Frames already queued are still answered. Idempotent.
  void Close();
  bool closed() const;

  // Index of the last processed frame, if any.
  std::optional<uint64_t> last_processed_index() const;

  // Idle: no open Track stream, nothing queued, no frame for `timeout`.
  bool IsIdle(absl::Time now, absl::Duration timeout) const;

  SessionInfo Info() const;

  // Sessions destroyed so far in this process (the server trims the heap
  // after sessions go away; see vo_server.cc).
  static uint64_t num_destroyed();

 private:
  struct PendingFrame;

  void Decode(const std::shared_ptr<PendingFrame>& frame);
  // Schedules DrainOne if the head of the queue is ready and no drain runs.
  bool ShouldScheduleDrainLocked();
  // Answers the head of the queue (one frame, for fairness between sessions
  // sharing the pool) and re-posts itself while more frames are ready.
  void DrainOne();
  FrameAnswer Process(PendingFrame& frame);
  // The answer from the trajectory for a frame at or below `last`.
  FrameAnswer Replay(const PendingFrame& frame, uint64_t last);
  FrameAnswer Reject(const PendingFrame& frame, const absl::Status& status);
  // The one replay rule: at or below the last processed frame.
  bool IsReplayLocked(uint64_t index) const;
  void NotifyWatchers();

  const std::string id_;
  const SessionConfig config_;
  WorkerPool* const pool_;
  Metrics* const metrics_;
  const Clock clock_;
  const absl::Time create_time_;

  // Only touched by the (single) running DrainOne.
  std::unique_ptr<StereoOdometry> engine_;
  CheckpointStore* checkpoints_ = nullptr;
  std::string checkpoint_buffer_;  // engine snapshot, reused frame to frame

  TrajectoryStore trajectory_;

  mutable std::mutex mu_;
  std::deque<std::shared_ptr<PendingFrame>> queue_;
  bool drain_scheduled_ = false;
  std::optional<uint64_t> last_processed_;
  std::optional<TrackingState> last_state_;
  uint64_t frames_processed_ = 0;
  uint64_t frames_replayed_ = 0;
  uint64_t frames_rejected_ = 0;
  int num_streams_ = 0;
  bool closed_ = false;
  absl::Time last_activity_;

  // Lock order: watchers_mu_ -> a watcher's own lock -> trajectory lock.
  mutable std::mutex watchers_mu_;
  std::vector<SessionWatcher*> watchers_;
};

}  // namespace vo::server

#endif  // VO_SERVER_SRC_SESSION_H_
