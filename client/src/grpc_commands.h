#ifndef VO_CLIENT_SRC_GRPC_COMMANDS_H_
#define VO_CLIENT_SRC_GRPC_COMMANDS_H_

// The options of the gRPC commands (see commands.h for the shape).

#include <cstdint>
#include <optional>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "flags.h"
#include "grpc_flags.h"
#include "vo/client/stream_batch.h"
#include "vo/client/stream_sequence.h"
#include "vo/client/vo_service_client.h"
#include "vo/core/trajectory_io.h"

namespace vo::client {

// stream: a sequence through vo_server, with run's outputs.
struct StreamCommandOptions {
  StreamSequenceOptions stream;  // its on_start and stream.on_pose are set by the command
  RunOutputs outputs;
};
absl::StatusOr<StreamCommandOptions> StreamCommandOptionsFromFlags();
absl::Status RunStreamCommand(const StreamCommandOptions& options);

// watch: follows a live session.
struct WatchCommandOptions {
  ChannelOptions channel;
  std::string session_id;
  // First replay the stored poses from this frame; unset: live poses only.
  std::optional<uint64_t> from_frame;
  int64_t max_poses = 0;  // 0: until the session ends
  std::string output_path;
  TrajectoryFormat format = TrajectoryFormat::kKitti;
  std::string stats_csv_path;
  bool json = false;
};
absl::StatusOr<WatchCommandOptions> WatchCommandOptionsFromFlags();
absl::Status RunWatchCommand(const WatchCommandOptions& options);

// sessions: lists the server's sessions.
struct SessionsCommandOptions {
  UnaryCallOptions call;
  bool json = false;
};
absl::StatusOr<SessionsCommandOptions> SessionsCommandOptionsFromFlags();
absl::Status RunSessionsCommand(const SessionsCommandOptions& options);

// health: the server's health service; a failure unless SERVING.
using HealthCommandOptions = UnaryCallOptions;
absl::Status RunHealthCommand(const HealthCommandOptions& options);

// batch: many sequences over several servers.
struct BatchCommandOptions {
  StreamBatchOptions batch;  // its on_progress is set by the command
  bool json = false;
};
absl::StatusOr<BatchCommandOptions> BatchCommandOptionsFromFlags();
absl::Status RunBatchCommand(const BatchCommandOptions& options);

}  // namespace vo::client

#endif  // VO_CLIENT_SRC_GRPC_COMMANDS_H_
