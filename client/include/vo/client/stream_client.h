#ifndef VO_CLIENT_STREAM_CLIENT_H_
#define VO_CLIENT_STREAM_CLIENT_H_

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "vo/client/grpc_conversion.h"
#include "vo/client/sequence_input.h"
#include "vo/client/vo_service_client.h"
#include "vo/core/stereo_odometry.h"
#include "vo/v1/visual_odometry.pb.h"

namespace vo::client {

// Where streamed frames come from. Load() is called on the stream's producer
// thread, in increasing index order, at most once per index.
class FrameSource {
 public:
  virtual ~FrameSource() = default;
  virtual int num_frames() const = 0;
  // Frame `index` ready for the wire: timestamp and encoded images (session
  // id and frame index are filled in by the stream). The error ends the
  // stream after the frames before it are answered.
  virtual absl::StatusOr<vo::v1::Frame> Load(int index) const = 0;
};

// Frames of a KITTI-layout sequence. PNG: the files are sent as stored (no
// decoding on the client). RAW and JPEG: decoded (and re-encoded for JPEG)
// on the producer thread. With a raw calibration (--calib) the raw images
// are sent and the server rectifies them. `input` is not owned.
std::unique_ptr<FrameSource> MakeSequenceFrameSource(const SequenceInput* input,
                                                     FrameEncoding encoding, int jpeg_quality = 95);

// Loads every frame of `inner` up front and serves copies of them, so that
// the client's own decoding neither delays frames nor competes with the
// server for the CPU while streaming (benchmarks on one machine, replaying a
// clip). A frame that fails to load keeps its error for Load(). Refuses
// (ResourceExhausted) once the frames would take more than `max_bytes`.
absl::StatusOr<std::unique_ptr<FrameSource>> PreloadFrames(const FrameSource& inner,
                                                           int64_t max_bytes);

// The session a sequence needs: its calibration (rectified or raw) and the
// engine options.
SessionSpec SessionSpecForSequence(const SequenceInput& input, const StereoOdometryOptions& options,
                                   const std::string& label);

// The final answer for one frame.
struct PoseRecord {
  int source_index = 0;
  uint64_t frame_index = 0;
  absl::Status error;  // per-frame error; `result` is unset then
  TrackResult result;
  bool replayed = false;    // answered from the server's stored trajectory
  double latency_ms = 0.0;  // last send -> answer, client clock
  double server_total_ms = 0.0;
  double server_decode_ms = 0.0;
  double server_queue_ms = 0.0;
};

struct StreamOptions {
  // Frames sent and not yet answered. More hides the round trip; the server
  // reads at most its own limit (CreatedSession::limits) ahead anyway.
  int window = 4;
  // Frames per second to send at (real-time playback); 0 = as fast as the
  // window allows.
  double rate_hz = 0.0;
  // Consecutive failed attempts to (re)open the stream before giving up; an
  // attempt that gets at least one new answer resets the count.
  int max_reconnects = 5;
  absl::Duration initial_backoff = absl::Milliseconds(200);
  absl::Duration max_backoff = absl::Seconds(5);
  // Deadline of one stream attempt: base + remaining frames * per_frame
  // (per_frame grows to 2 / rate_hz at low rates), so long sequences are
  // not cut off and a stuck server is.
  absl::Duration base_deadline = absl::Seconds(30);
  absl::Duration per_frame_deadline = absl::Seconds(2);
  // Called for every answer (including per-frame errors), in frame order, on
  // a gRPC thread: keep it short.
  std::function<void(const PoseRecord&)> on_pose;
  // Testing hook, called after each answer with the number of answers so
  // far: returning true cancels the current stream attempt as if the link
  // had dropped, and the client resumes.
  std::function<bool(int answers)> drop_link_after;
};

struct StreamResult {
  std::vector<PoseRecord> poses;  // one per frame, in frame order
  int num_frame_errors = 0;
  int num_replayed = 0;
  int num_reconnects = 0;
  // Times the stream followed the session to its owner replica
  // (kOwnerMetadataKey); not counted in num_reconnects.
  int num_redirects = 0;
  int64_t bytes_sent = 0;    // Frame messages, resends included
  double wall_time_s = 0.0;  // first send -> last answer
  // The same two instants on the system clock (InfinitePast when nothing
  // was sent).
  absl::Time first_send_time = absl::InfinitePast();
  absl::Time last_answer_time = absl::InfinitePast();
  double fps = 0.0;  // answered frames / wall time
  double latency_p50_ms = 0.0;
  double latency_p99_ms = 0.0;
  // What streaming adds to the engine: per processed frame, latency minus
  // the Track() time the server reports (transport, queueing, decoding,
  // session bookkeeping); replayed and rejected frames are left out.
  double added_latency_p50_ms = 0.0;
  double added_latency_p99_ms = 0.0;
};

// Streams every frame of `source` to session `session_id` on one Track
// stream, with `options.window` frames in flight. Frames are loaded on a
// producer thread; answers are matched to frames in order. When the stream
// breaks (UNAVAILABLE, a reset, a cancel) it reconnects with backoff and
// resends the frames that have no answer yet: the server answers the ones it
// already processed from its trajectory (replayed), so no frame is processed
// twice and none is missing. Every attempt carries the session id in request
// metadata (kSessionMetadataKey); when a replica answers that another one
// owns the session (UNAVAILABLE + kOwnerMetadataKey), the stream moves there
// (client.FollowOwner, at most kMaxOwnerRedirects times) and resumes.
//
// Per-frame errors are results (PoseRecord::error), not failures. Returns an
// error for a stream-level failure that retrying cannot fix (NOT_FOUND,
// RESOURCE_EXHAUSTED, a frame that cannot be loaded, retries exhausted).
// Blocks the calling thread; `client` must outlive the call.
absl::StatusOr<StreamResult> StreamFrames(VoServiceClient& client, const std::string& session_id,
                                          const FrameSource& source, const StreamOptions& options);

// Percentile (0..100) of `values` by nearest rank; 0 when empty.
double Percentile(std::vector<double> values, double percent);

}  // namespace vo::client

#endif  // VO_CLIENT_STREAM_CLIENT_H_
