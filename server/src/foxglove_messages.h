#ifndef VO_SERVER_SRC_FOXGLOVE_MESSAGES_H_
#define VO_SERVER_SRC_FOXGLOVE_MESSAGES_H_

// The Foxglove WebSocket protocol v1 (subprotocol foxglove.websocket.v1) as
// far as vo_server speaks it: the JSON text messages, the binary message-data
// frame, and the JSON payloads and JSON schemas of the channels of a session.
// Pure functions, no sockets, so they are tested on their own.

#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "types.h"

namespace vo::server {

inline constexpr absl::string_view kFoxgloveSubprotocol = "foxglove.websocket.v1";

// One advertised channel. Every payload is JSON described by a JSON schema.
struct FoxgloveChannel {
  uint32_t id = 0;
  std::string topic;
  std::string schema_name;  // e.g. foxglove.PoseInFrame
  std::string schema;       // JSON Schema text
};

std::string FoxgloveServerInfo(absl::string_view name, absl::string_view session_id);
std::string FoxgloveAdvertise(const std::vector<FoxgloveChannel>& channels);
std::string FoxgloveUnadvertise(const std::vector<uint32_t>& channel_ids);
// level: 0 info, 1 warning, 2 error.
std::string FoxgloveStatus(int level, absl::string_view message);

// Opcode 0x01: subscription id and log time (ns), little-endian, then the payload.
std::string FoxgloveMessageData(uint32_t subscription_id, uint64_t log_time_ns,
                                absl::string_view payload);

// A client's text message. Only subscribe and unsubscribe act; any other op
// is kOther (the server announces no other capability).
struct FoxgloveClientOp {
  enum class Kind { kSubscribe, kUnsubscribe, kOther };
  Kind kind = Kind::kOther;
  std::string op;
  struct Subscription {
    uint32_t id = 0;
    uint32_t channel_id = 0;
  };
  std::vector<Subscription> subscriptions;  // kSubscribe
  std::vector<uint32_t> subscription_ids;   // kUnsubscribe
};
// InvalidArgument for text that is not JSON or a known op with bad fields.
absl::StatusOr<FoxgloveClientOp> ParseFoxgloveClientOp(absl::string_view text);

// Payloads. Frame `world` is the session's world (its first camera);
// `camera_frame` is the session's camera frame in /tf.
std::string FoxglovePoseInFrame(const TrajectoryEntry& entry);
std::string FoxglovePosesInFrame(const std::vector<TrajectoryEntry>& trajectory);
std::string FoxgloveFrameTransform(const TrajectoryEntry& entry, absl::string_view camera_frame);
std::string FoxgloveTrackStats(const TrajectoryEntry& entry);

// JSON schemas of the payloads above.
const std::string& PoseInFrameSchema();
const std::string& PosesInFrameSchema();
const std::string& FrameTransformSchema();
const std::string& TrackStatsSchema();

}  // namespace vo::server

#endif  // VO_SERVER_SRC_FOXGLOVE_MESSAGES_H_
