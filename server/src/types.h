#ifndef VO_SERVER_SRC_TYPES_H_
#define VO_SERVER_SRC_TYPES_H_

#include <cstdint>
#include <functional>
#include <opencv2/core.hpp>
#include <optional>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "absl/time/time.h"
#include "vo/core/stereo_odometry.h"
#include "vo/core/stereo_rig.h"

namespace vo::server {

// Wall clock, injectable so tests can drive idle eviction without sleeping.
using Clock = std::function<absl::Time()>;

// A session id for logs: the first 8 random hex digits, after the replica
// tag if the id has one ("<tag>-<32 hex>"), so sessions of one replica do
// not all log as their shared tag. Never the whole id: it is a secret.
inline std::string ShortSessionId(absl::string_view id) {
  const size_t dash = id.rfind('-');
  if (dash != absl::string_view::npos) id.remove_prefix(dash + 1);
  return std::string(id.substr(0, 8));
}

// Limits every stream of every session obeys (from the vo_server flags).
struct StreamLimits {
  int max_frames_in_flight = 4;        // per Track stream
  int64_t max_image_pixels = 1 << 22;  // width * height of one image
  int64_t max_message_bytes = 0;       // largest Frame accepted by gRPC
  int session_idle_timeout_s = 300;
};

// Server-side time of one frame, milliseconds.
struct ServerFrameTimings {
  double queue_ms = 0.0;   // waiting behind earlier frames of the session
  double decode_ms = 0.0;  // decode + rectification
  double total_ms = 0.0;   // received -> answer ready
};

// One processed frame as stored in a session's trajectory (and replayed from
// it): the engine result plus the server timings of the original answer.
struct TrajectoryEntry {
  uint64_t frame_index = 0;
  TrackResult result;
  ServerFrameTimings timings;
};

// A frame as a session takes it: the reactor that read it keeps the wire
// encoding behind `decode`, so the session never sees a message.
struct IncomingFrame {
  uint64_t index = 0;
  int64_t timestamp_ns = 0;
  // Checks and decodes both images (and a disparity map) at `input_size`,
  // the size of the images as sent. Runs on the worker pool, and only for a
  // frame that is not already known to be a replay.
  std::function<absl::StatusOr<StereoFrame>(cv::Size input_size)> decode;
};

// A session's answer to one frame.
struct FrameAnswer {
  uint64_t frame_index = 0;
  int64_t timestamp_ns = 0;  // as submitted, for an answer without an entry
  // OK: `entry` holds the pose (tracked now, or the stored one for a
  // replay). Otherwise the frame's own error; the stream goes on.
  absl::Status status;
  TrajectoryEntry entry;
  bool replayed = false;
};

// A point-in-time copy of a session's counters (ListSessions, CloseSession).
struct SessionInfo {
  std::string id;
  std::string label;
  uint64_t frames_processed = 0;
  uint64_t frames_replayed = 0;
  uint64_t frames_rejected = 0;
  std::optional<uint64_t> last_frame_index;
  std::optional<TrackingState> state;  // of the last processed frame
  absl::Time create_time;
  absl::Time last_activity_time;
  int num_track_streams = 0;
  int num_watchers = 0;
  StereoRig rig;
};

}  // namespace vo::server

#endif  // VO_SERVER_SRC_TYPES_H_
