#ifndef VO_CLIENT_STREAM_BATCH_H_
#define VO_CLIENT_STREAM_BATCH_H_

#include <functional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "vo/client/batch_plan.h"
#include "vo/client/batch_scheduler.h"
#include "vo/client/grpc_conversion.h"
#include "vo/client/sequence_input.h"
#include "vo/client/stream_client.h"
#include "vo/client/vo_service_client.h"
#include "vo/core/evaluation.h"
#include "vo/core/options.h"
#include "vo/core/trajectory_io.h"

namespace vo::client {

// Whole sequences distributed over several vo_server instances, one session
// per sequence, with failover when a server dies.
struct StreamBatchOptions {
  // HOST:PORT of every server; at least one.
  std::vector<std::string> servers;
  // TLS and bearer token, the same for every server (target is replaced).
  ChannelOptions channel;
  // The sequences (see FindBatchSequences); outputs are named after them.
  std::vector<BatchSequence> sequences;
  CameraPair camera = CameraPair::kGray;
  // OpenCV YAML calibration of a raw pair, for every sequence; empty: each
  // sequence's calib.txt.
  std::string calib_path;
  // When set, each sequence is scored against <ground_truth_dir>/<name>.txt,
  // which must exist; otherwise against its own poses.txt when it has one.
  std::string ground_truth_dir;
  StereoOdometryOptions engine;
  EvaluationOptions evaluation;
  // Pose files OUTPUT_DIR/<name>.txt in this format; with write_stats also
  // OUTPUT_DIR/<name>.csv. The folder is created.
  std::string output_dir;
  TrajectoryFormat format = TrajectoryFormat::kKitti;
  bool write_stats = false;
  FrameEncoding encoding = FrameEncoding::kPng;
  int jpeg_quality = 95;
  // Window, rate and reconnects of every stream (on_pose is not used).
  StreamOptions stream;
  // parallel, max_attempts, no_server_timeout; num_servers is set from
  // `servers`.
  BatchSchedulerOptions scheduling;
  // Deadline of CreateSession and CloseSession.
  absl::Duration rpc_timeout = absl::Seconds(10);
  // Called as answers arrive, from several gRPC threads but one call at a
  // time: frames answered over all running sequences (a sequence that moves
  // to another server starts again at 0), and sequences done.
  std::function<void(int frames_answered, int total_frames, int sequences_done)> on_progress;
};

struct StreamBatchReport {
  std::vector<BatchSequenceReport> sequences;  // in the order of the options
  BatchTotals totals;
};

// Runs every sequence to its end exactly once: its pose file is written
// (atomically) by the attempt that finished, or it is reported failed. A
// sequence whose server fails starts again from frame 0 on another server:
// the session died with the server, and a fresh session gives exactly the
// poses of an unbroken run (the engine is deterministic), so nothing is lost
// or duplicated. A rejected frame, a bad option or a failed write fails the
// sequence on any server, so it is not retried.
//
// An error only for what fails before any server is contacted: a sequence or
// ground truth that cannot be read, an output folder that cannot be created.
// Per-sequence failures are in the report (totals.failed).
absl::StatusOr<StreamBatchReport> StreamBatch(const StreamBatchOptions& options);

}  // namespace vo::client

#endif  // VO_CLIENT_STREAM_BATCH_H_
