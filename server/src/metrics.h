#ifndef VO_SERVER_SRC_METRICS_H_
#define VO_SERVER_SRC_METRICS_H_

#include <array>
#include <atomic>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "vo/core/stereo_odometry.h"

namespace vo::server {

// Per-frame stages with a latency histogram.
enum class Stage {
  kQueue,    // waiting behind earlier frames of the session
  kDecode,   // image decode + rectification
  kPyramid,  // engine stages (TrackResult::timings) ...
  kDetect,
  kStereo,
  kTemporal,
  kMotion,
  kDense,        // dense stereo (depth bm / sgbm)
  kTrack,        // engine total
  kServerTotal,  // frame received -> answer ready
};
inline constexpr int kNumStages = 10;

enum class SessionEndReason { kClosed, kEvicted };
enum class StreamKind { kTrack, kWatch };

// Counters and histograms for operators, rendered in the Prometheus text
// exposition format (version 0.0.4). Thread-safe; counters are lock-free,
// histograms take a short lock.
class Metrics {
 public:
  Metrics();

  void SessionCreated();
  // A session continued from another replica's checkpoints (not counted as
  // created: it was created once, elsewhere).
  void SessionAdopted();
  uint64_t sessions_adopted() const;
  void SessionEnded(SessionEndReason reason);
  void SessionCreateFailed(absl::StatusCode code);
  void FrameProcessed(TrackingState state);
  void FrameReplayed();
  void FrameRejected(absl::StatusCode code);
  void StreamStarted(StreamKind kind);
  void StreamEnded(StreamKind kind);
  void ObserveStageMs(Stage stage, double ms);

  int64_t active_sessions() const;
  uint64_t frames_processed() const;
  uint64_t frames_replayed() const;
  uint64_t frame_errors(absl::StatusCode code) const;

  std::string RenderPrometheus() const;

 private:
  struct Histogram {
    std::vector<uint64_t> bucket_counts;  // per upper bound, not cumulative
    uint64_t count = 0;
    double sum_s = 0.0;
  };
  static constexpr int kNumCodes = 17;  // google.rpc.Code 0..16

  std::atomic<uint64_t> sessions_created_{0};
  std::atomic<uint64_t> sessions_adopted_{0};
  std::array<std::atomic<uint64_t>, 2> sessions_ended_{};
  std::array<std::atomic<uint64_t>, kNumCodes> session_create_errors_{};
  std::array<std::atomic<uint64_t>, 3> frames_processed_{};  // by TrackingState
  std::atomic<uint64_t> frames_replayed_{0};
  std::array<std::atomic<uint64_t>, kNumCodes> frame_errors_{};
  std::array<std::atomic<int64_t>, 2> streams_active_{};

  const std::vector<double> bucket_bounds_s_;
  mutable std::mutex histogram_mu_;
  std::array<Histogram, kNumStages> histograms_;
};

// Serves Metrics::RenderPrometheus() on GET /metrics with cpp-httplib, on its
// own thread. The server does not own `metrics`, which must outlive it.
class MetricsHttpServer {
 public:
  // `listen` is HOST:PORT (port 0 picks a free one). InvalidArgument for a bad
  // address, Unavailable when it cannot bind.
  static absl::StatusOr<std::unique_ptr<MetricsHttpServer>> Start(const std::string& listen,
                                                                  const Metrics* metrics);
  ~MetricsHttpServer();  // stops and joins

  int port() const { return port_; }

 private:
  struct Impl;
  explicit MetricsHttpServer(std::unique_ptr<Impl> impl, int port);
  std::unique_ptr<Impl> impl_;
  int port_;
};

// Splits "host:port" / "[v6]:port". InvalidArgument when malformed.
absl::Status SplitHostPort(const std::string& address, std::string* host, int* port);

}  // namespace vo::server

#endif  // VO_SERVER_SRC_METRICS_H_
