#include "foxglove_messages.h"

#include <nlohmann/json.hpp>
#include <utility>

#include "vo/core/stereo_odometry.h"

namespace vo::server {
namespace {

using Json = nlohmann::json;

Json Time(int64_t timestamp_ns) {
  // Foxglove times are unsigned: a negative timestamp (never from KITTI) clamps to 0.
  const int64_t ns = timestamp_ns > 0 ? timestamp_ns : 0;
  return {{"sec", ns / 1000000000}, {"nsec", ns % 1000000000}};
}

Json Vector3(const Eigen::Vector3d& v) { return {{"x", v.x()}, {"y", v.y()}, {"z", v.z()}}; }

Json Quaternion(const Eigen::Quaterniond& q) {
  return {{"x", q.x()}, {"y", q.y()}, {"z", q.z()}, {"w", q.w()}};
}

Json Pose(const Rigid3d& world_from_cam) {
  return {{"position", Vector3(world_from_cam.translation)},
          {"orientation", Quaternion(world_from_cam.rotation)}};
}

Json NumberObject(std::initializer_list<const char*> names) {
  Json properties = Json::object();
  Json required = Json::array();
  for (const char* name : names) {
    properties[name] = {{"type", "number"}};
    required.push_back(name);
  }
  return {{"type", "object"}, {"properties", properties}, {"required", required}};
}

Json TimeSchema() {
  return {{"type", "object"},
          {"properties", {{"sec", {{"type", "integer"}}}, {"nsec", {{"type", "integer"}}}}},
          {"required", {"sec", "nsec"}}};
}

Json PoseSchema() {
  return {{"type", "object"},
          {"properties",
           {{"position", NumberObject({"x", "y", "z"})},
            {"orientation", NumberObject({"x", "y", "z", "w"})}}},
          {"required", {"position", "orientation"}}};
}

std::string Dump(const Json& json) { return json.dump(); }

}  // namespace

std::string FoxgloveServerInfo(absl::string_view name, absl::string_view session_id) {
  return Dump({{"op", "serverInfo"},
               {"name", std::string(name)},
               {"capabilities", Json::array()},
               {"supportedEncodings", Json::array()},
               {"metadata", Json::object()},
               {"sessionId", std::string(session_id)}});
}

std::string FoxgloveAdvertise(const std::vector<FoxgloveChannel>& channels) {
  Json list = Json::array();
  for (const FoxgloveChannel& c : channels) {
    list.push_back({{"id", c.id},
                    {"topic", c.topic},
                    {"encoding", "json"},
                    {"schemaName", c.schema_name},
                    {"schema", c.schema},
                    {"schemaEncoding", "jsonschema"}});
  }
  return Dump({{"op", "advertise"}, {"channels", list}});
}

std::string FoxgloveUnadvertise(const std::vector<uint32_t>& channel_ids) {
  return Dump({{"op", "unadvertise"}, {"channelIds", channel_ids}});
}

std::string FoxgloveStatus(int level, absl::string_view message) {
  return Dump({{"op", "status"}, {"level", level}, {"message", std::string(message)}});
}

std::string FoxgloveMessageData(uint32_t subscription_id, uint64_t log_time_ns,
                                absl::string_view payload) {
  std::string frame(1 + 4 + 8, '\0');
  frame[0] = 0x01;
  for (int i = 0; i < 4; ++i) frame[1 + i] = static_cast<char>(subscription_id >> (8 * i));
  for (int i = 0; i < 8; ++i) frame[5 + i] = static_cast<char>(log_time_ns >> (8 * i));
  frame.append(payload.data(), payload.size());
  return frame;
}

absl::StatusOr<FoxgloveClientOp> ParseFoxgloveClientOp(absl::string_view text) {
  // Parsing without exceptions: a malformed message is the client's error,
  // never the server's.
  Json json = Json::parse(text.begin(), text.end(), nullptr, /*allow_exceptions=*/false);
  if (json.is_discarded() || !json.is_object() || !json.contains("op") || !json["op"].is_string()) {
    return absl::InvalidArgumentError("expected a JSON object with a string 'op'");
  }
  FoxgloveClientOp result;
  result.op = json["op"].get<std::string>();
  auto is_id = [](const Json& j) {
    return j.is_number_unsigned() && j.get<uint64_t>() <= 0xffffffffu;
  };
  if (result.op == "subscribe") {
    result.kind = FoxgloveClientOp::Kind::kSubscribe;
    if (!json.contains("subscriptions") || !json["subscriptions"].is_array()) {
      return absl::InvalidArgumentError("subscribe needs an array 'subscriptions'");
    }
    for (const Json& s : json["subscriptions"]) {
      if (!s.is_object() || !s.contains("id") || !s.contains("channelId") || !is_id(s["id"]) ||
          !is_id(s["channelId"])) {
        return absl::InvalidArgumentError("a subscription needs integer 'id' and 'channelId'");
      }
      result.subscriptions.push_back({s["id"].get<uint32_t>(), s["channelId"].get<uint32_t>()});
    }
  } else if (result.op == "unsubscribe") {
    result.kind = FoxgloveClientOp::Kind::kUnsubscribe;
    if (!json.contains("subscriptionIds") || !json["subscriptionIds"].is_array()) {
      return absl::InvalidArgumentError("unsubscribe needs an array 'subscriptionIds'");
    }
    for (const Json& id : json["subscriptionIds"]) {
      if (!is_id(id)) return absl::InvalidArgumentError("subscription ids are integers");
      result.subscription_ids.push_back(id.get<uint32_t>());
    }
  }
  return result;
}

std::string FoxglovePoseInFrame(const TrajectoryEntry& entry) {
  return Dump({{"timestamp", Time(entry.result.timestamp_ns)},
               {"frame_id", "world"},
               {"pose", Pose(entry.result.world_from_cam)}});
}

std::string FoxglovePosesInFrame(const std::vector<TrajectoryEntry>& trajectory) {
  Json poses = Json::array();
  for (const TrajectoryEntry& e : trajectory) poses.push_back(Pose(e.result.world_from_cam));
  const int64_t t = trajectory.empty() ? 0 : trajectory.back().result.timestamp_ns;
  return Dump({{"timestamp", Time(t)}, {"frame_id", "world"}, {"poses", poses}});
}

std::string FoxgloveFrameTransform(const TrajectoryEntry& entry, absl::string_view camera_frame) {
  const Rigid3d& pose = entry.result.world_from_cam;
  return Dump({{"timestamp", Time(entry.result.timestamp_ns)},
               {"parent_frame_id", "world"},
               {"child_frame_id", std::string(camera_frame)},
               {"translation", Vector3(pose.translation)},
               {"rotation", Quaternion(pose.rotation)}});
}

std::string FoxgloveTrackStats(const TrajectoryEntry& entry) {
  const TrackResult& r = entry.result;
  const StageTimings& t = r.timings;
  return Dump({{"frame_index", entry.frame_index},
               {"timestamp_ns", r.timestamp_ns},
               {"state", std::string(ToString(r.state))},
               {"num_features", r.num_features},
               {"num_stereo_matches", r.num_stereo_matches},
               {"num_temporal_matches", r.num_temporal_matches},
               {"num_inliers", r.num_inliers},
               {"reprojection_rmse_px", r.reprojection_rmse_px},
               {"disparity_offset_px", r.disparity_offset_px},
               {"radial_k1", r.radial_k1},
               {"is_keyframe", r.is_keyframe},
               {"message", r.message},
               {"timings_ms",
                {{"pyramid", t.pyramid_ms},
                 {"detect", t.detect_ms},
                 {"stereo", t.stereo_ms},
                 {"temporal", t.temporal_ms},
                 {"motion", t.motion_ms},
                 {"dense", t.dense_ms},
                 {"total", t.total_ms}}},
               {"server_timings_ms",
                {{"queue", entry.timings.queue_ms},
                 {"decode", entry.timings.decode_ms},
                 {"total", entry.timings.total_ms}}}});
}

const std::string& PoseInFrameSchema() {
  static const std::string* schema = new std::string(Dump(
      {{"title", "foxglove.PoseInFrame"},
       {"type", "object"},
       {"properties",
        {{"timestamp", TimeSchema()}, {"frame_id", {{"type", "string"}}}, {"pose", PoseSchema()}}},
       {"required", {"timestamp", "frame_id", "pose"}}}));
  return *schema;
}

const std::string& PosesInFrameSchema() {
  static const std::string* schema =
      new std::string(Dump({{"title", "foxglove.PosesInFrame"},
                            {"type", "object"},
                            {"properties",
                             {{"timestamp", TimeSchema()},
                              {"frame_id", {{"type", "string"}}},
                              {"poses", {{"type", "array"}, {"items", PoseSchema()}}}}},
                            {"required", {"timestamp", "frame_id", "poses"}}}));
  return *schema;
}

const std::string& FrameTransformSchema() {
  static const std::string* schema = new std::string(
      Dump({{"title", "foxglove.FrameTransform"},
            {"type", "object"},
            {"properties",
             {{"timestamp", TimeSchema()},
              {"parent_frame_id", {{"type", "string"}}},
              {"child_frame_id", {{"type", "string"}}},
              {"translation", NumberObject({"x", "y", "z"})},
              {"rotation", NumberObject({"x", "y", "z", "w"})}}},
            {"required",
             {"timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"}}}));
  return *schema;
}

const std::string& TrackStatsSchema() {
  static const std::string* schema = new std::string(Dump(
      {{"title", "vo.TrackStats"},
       {"type", "object"},
       {"properties",
        {{"frame_index", {{"type", "integer"}}},
         {"timestamp_ns", {{"type", "integer"}}},
         {"state", {{"type", "string"}, {"enum", {"initializing", "tracking", "lost"}}}},
         {"num_features", {{"type", "integer"}}},
         {"num_stereo_matches", {{"type", "integer"}}},
         {"num_temporal_matches", {{"type", "integer"}}},
         {"num_inliers", {{"type", "integer"}}},
         {"reprojection_rmse_px", {{"type", "number"}}},
         {"disparity_offset_px", {{"type", "number"}}},
         {"radial_k1", {{"type", "number"}}},
         {"is_keyframe", {{"type", "boolean"}}},
         {"message", {{"type", "string"}}},
         {"timings_ms",
          NumberObject({"pyramid", "detect", "stereo", "temporal", "motion", "dense", "total"})},
         {"server_timings_ms", NumberObject({"queue", "decode", "total"})}}},
       {"required", {"frame_index", "timestamp_ns", "state", "num_inliers"}}}));
  return *schema;
}

}  // namespace vo::server
