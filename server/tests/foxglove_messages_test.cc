#include "foxglove_messages.h"

#include <gtest/gtest.h>

#include <cmath>
#include <nlohmann/json.hpp>
#include <string>

#include "foxglove_handshake.h"

namespace vo::server {
namespace {

using Json = nlohmann::json;

TrajectoryEntry SampleEntry() {
  TrajectoryEntry entry;
  entry.frame_index = 7;
  entry.result.timestamp_ns = 3'250'000'001;
  entry.result.state = TrackingState::kTracking;
  entry.result.world_from_cam =
      Rigid3d(Eigen::Quaterniond(Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitY())),
              Eigen::Vector3d(0.1, -0.2, 12.345678901234567));
  entry.result.num_inliers = 123;
  entry.result.timings.total_ms = 18.5;
  entry.timings.decode_ms = 2.25;
  return entry;
}

TEST(FoxgloveMessageData, HeaderIsOpcodeSubscriptionAndLogTimeLittleEndian) {
  const std::string frame = FoxgloveMessageData(0x01020304u, 0x1122334455667788ull, "{}");
  ASSERT_EQ(frame.size(), 1u + 4u + 8u + 2u);
  EXPECT_EQ(frame[0], 0x01);
  EXPECT_EQ(static_cast<uint8_t>(frame[1]), 0x04);
  EXPECT_EQ(static_cast<uint8_t>(frame[4]), 0x01);
  EXPECT_EQ(static_cast<uint8_t>(frame[5]), 0x88);
  EXPECT_EQ(static_cast<uint8_t>(frame[12]), 0x11);
  EXPECT_EQ(frame.substr(13), "{}");
}

TEST(FoxglovePoseInFrame, CarriesThePoseExactlyInFrameWorld) {
  const TrajectoryEntry entry = SampleEntry();
  const Json json = Json::parse(FoxglovePoseInFrame(entry));
  EXPECT_EQ(json["frame_id"], "world");
  EXPECT_EQ(json["timestamp"]["sec"], 3);
  EXPECT_EQ(json["timestamp"]["nsec"], 250'000'001);
  // Round-trip doubles: the viewer's pose equals GetTrajectory's bit for bit.
  EXPECT_EQ(json["pose"]["position"]["z"].get<double>(), 12.345678901234567);
  EXPECT_EQ(json["pose"]["orientation"]["y"].get<double>(),
            entry.result.world_from_cam.rotation.y());
  EXPECT_EQ(json["pose"]["orientation"]["w"].get<double>(),
            entry.result.world_from_cam.rotation.w());
}

TEST(FoxgloveFrameTransform, LinksWorldToTheSessionCamera) {
  const Json json = Json::parse(FoxgloveFrameTransform(SampleEntry(), "vo/abcd1234/camera"));
  EXPECT_EQ(json["parent_frame_id"], "world");
  EXPECT_EQ(json["child_frame_id"], "vo/abcd1234/camera");
  EXPECT_DOUBLE_EQ(json["translation"]["x"].get<double>(), 0.1);
}

TEST(FoxglovePosesInFrame, HoldsEveryPoseAndTheLastTime) {
  TrajectoryEntry second = SampleEntry();
  second.result.timestamp_ns = 4'000'000'000;
  const Json json = Json::parse(FoxglovePosesInFrame({SampleEntry(), second}));
  EXPECT_EQ(json["poses"].size(), 2u);
  EXPECT_EQ(json["timestamp"]["sec"], 4);
  EXPECT_EQ(Json::parse(FoxglovePosesInFrame({}))["poses"].size(), 0u);
}

TEST(FoxgloveTrackStats, HasStateCountsAndTimings) {
  const Json json = Json::parse(FoxgloveTrackStats(SampleEntry()));
  EXPECT_EQ(json["frame_index"], 7);
  EXPECT_EQ(json["state"], "tracking");
  EXPECT_EQ(json["num_inliers"], 123);
  EXPECT_DOUBLE_EQ(json["timings_ms"]["total"].get<double>(), 18.5);
  EXPECT_DOUBLE_EQ(json["server_timings_ms"]["decode"].get<double>(), 2.25);
}

TEST(FoxgloveSchemas, AreObjectSchemasNamingEveryPayloadField) {
  const std::string payloads[] = {
      FoxglovePoseInFrame(SampleEntry()), FoxglovePosesInFrame({SampleEntry()}),
      FoxgloveFrameTransform(SampleEntry(), "c"), FoxgloveTrackStats(SampleEntry())};
  const std::string* schemas[] = {&PoseInFrameSchema(), &PosesInFrameSchema(),
                                  &FrameTransformSchema(), &TrackStatsSchema()};
  for (int i = 0; i < 4; ++i) {
    const Json schema = Json::parse(*schemas[i]);
    EXPECT_EQ(schema["type"], "object");
    const Json payload = Json::parse(payloads[i]);
    for (const auto& [key, value] : payload.items()) {
      EXPECT_TRUE(schema["properties"].contains(key)) << i << ": " << key;
    }
  }
}

TEST(FoxgloveAdvertise, ListsJsonChannelsWithJsonSchemas) {
  const Json json =
      Json::parse(FoxgloveAdvertise({{5, "/vo/x/pose", "foxglove.PoseInFrame", "{}"}}));
  EXPECT_EQ(json["op"], "advertise");
  ASSERT_EQ(json["channels"].size(), 1u);
  EXPECT_EQ(json["channels"][0]["id"], 5);
  EXPECT_EQ(json["channels"][0]["encoding"], "json");
  EXPECT_EQ(json["channels"][0]["schemaEncoding"], "jsonschema");
  EXPECT_EQ(Json::parse(FoxgloveUnadvertise({5, 6}))["channelIds"].size(), 2u);
}

TEST(ParseFoxgloveClientOp, ReadsSubscribeAndUnsubscribe) {
  absl::StatusOr<FoxgloveClientOp> sub = ParseFoxgloveClientOp(
      R"({"op":"subscribe","subscriptions":[{"id":0,"channelId":4},{"id":1,"channelId":2}]})");
  ASSERT_TRUE(sub.ok()) << sub.status();
  EXPECT_EQ(sub->kind, FoxgloveClientOp::Kind::kSubscribe);
  ASSERT_EQ(sub->subscriptions.size(), 2u);
  EXPECT_EQ(sub->subscriptions[0].channel_id, 4u);
  absl::StatusOr<FoxgloveClientOp> unsub =
      ParseFoxgloveClientOp(R"({"op":"unsubscribe","subscriptionIds":[1]})");
  ASSERT_TRUE(unsub.ok());
  EXPECT_EQ(unsub->subscription_ids, std::vector<uint32_t>{1});
  absl::StatusOr<FoxgloveClientOp> other = ParseFoxgloveClientOp(R"({"op":"advertise"})");
  ASSERT_TRUE(other.ok());
  EXPECT_EQ(other->kind, FoxgloveClientOp::Kind::kOther);
}

TEST(ParseFoxgloveClientOp, RefusesMalformedMessages) {
  for (const char* text :
       {"", "not json", "[]", R"({"op":3})", R"({"op":"subscribe"})",
        R"({"op":"subscribe","subscriptions":[{"id":-1,"channelId":1}]})",
        R"({"op":"subscribe","subscriptions":[{"id":1,"channelId":4294967296}]})",
        R"({"op":"unsubscribe","subscriptionIds":["a"]})"}) {
    EXPECT_EQ(ParseFoxgloveClientOp(text).status().code(), absl::StatusCode::kInvalidArgument)
        << text;
  }
}

TEST(FoxgloveAuthorization, PrefersTheHeaderThenTheTokenQuery) {
  EXPECT_EQ(FoxgloveAuthorization("Bearer abc", "/?token=zzz"), "Bearer abc");
  EXPECT_EQ(FoxgloveAuthorization("", "/?a=1&token=t%2Bk+x"), "Bearer t+k x");
  EXPECT_EQ(FoxgloveAuthorization("", "/"), "");
  EXPECT_EQ(FoxgloveAuthorization("", "/?tokens=abc"), "");
  EXPECT_TRUE(OffersFoxgloveSubprotocol({"x", "foxglove.websocket.v1"}));
  EXPECT_FALSE(OffersFoxgloveSubprotocol({"foxglove.websocket.v2"}));
}

}  // namespace
}  // namespace vo::server
