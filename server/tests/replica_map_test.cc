// Session affinity: replica tags in session ids (session_registry.h) and the
// service's answer for a session another replica owns (vo_service.h).

#include <gmock/gmock.h>
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <set>
#include <string>
#include <vector>

#include "service_harness.h"
#include "session_registry.h"
#include "vo/server/vo_server.h"
#include "vo_service.h"

namespace vo::server {
namespace {

constexpr char kSelf[] = "10.0.0.7:50051";
constexpr char kPeer[] = "10.0.0.8:50051";

TEST(ReplicaTag, IsTheFirstEightHexDigitsOfSha256) {
  // printf %s 127.0.0.1:50051 | sha256sum | cut -c1-8
  EXPECT_EQ(ReplicaTag("127.0.0.1:50051"), "82fb49a5");
  EXPECT_EQ(ReplicaTag(kSelf), "320fadde");
  EXPECT_NE(ReplicaTag(kSelf), ReplicaTag(kPeer));
}

TEST(GenerateSessionId, WithATagIsTagDashAndStill128RandomBits) {
  const std::string tag = ReplicaTag(kSelf);
  std::set<std::string> random_parts;
  for (int i = 0; i < 200; ++i) {
    absl::StatusOr<std::string> id = GenerateSessionId(tag);
    ASSERT_TRUE(id.ok()) << id.status();
    EXPECT_THAT(*id, ::testing::MatchesRegex("[0-9a-f]{8}-[0-9a-f]{32}"));
    EXPECT_EQ(id->substr(0, 8), tag);
    EXPECT_EQ(SessionIdReplicaTag(*id), tag);
    random_parts.insert(id->substr(9));
  }
  EXPECT_EQ(random_parts.size(), 200u);
}

TEST(GenerateSessionId, RefusesAMalformedTag) {
  for (const char* bad : {"abc", "0123456789", "0123456G", "0123456A", "0123-567"}) {
    SCOPED_TRACE(bad);
    EXPECT_EQ(GenerateSessionId(bad).status().code(), absl::StatusCode::kInvalidArgument);
  }
}

TEST(SessionIdReplicaTag, IsEmptyForUntaggedAndMalformedIds) {
  const std::string random(32, 'a');
  EXPECT_EQ(SessionIdReplicaTag("0a1b2c3d-" + random), "0a1b2c3d");
  EXPECT_EQ(SessionIdReplicaTag(random), "");
  EXPECT_EQ(SessionIdReplicaTag(""), "");
  EXPECT_EQ(SessionIdReplicaTag("0A1B2C3D-" + random), "");            // uppercase tag
  EXPECT_EQ(SessionIdReplicaTag("0a1b2c3d-" + random + "a"), "");      // too long
  EXPECT_EQ(SessionIdReplicaTag("0a1b2c3d-" + random.substr(1)), "");  // too short
  EXPECT_EQ(SessionIdReplicaTag("0a1b2c3d_" + random), "");            // not '-'
  EXPECT_EQ(SessionIdReplicaTag("0a1b2c3d-" + std::string(31, 'a') + "/"), "");
  EXPECT_EQ(SessionIdReplicaTag("0a1b2c3x-" + random), "");
}

TEST(ReplicaMap, DefaultIsASingleReplicaThatKnowsNoTags) {
  const ReplicaMap map;
  EXPECT_EQ(map.OwnerOf("0a1b2c3d-" + std::string(32, 'a')).kind,
            ReplicaMap::Owner::Kind::kUnknownTag);
  EXPECT_EQ(map.OwnerOf(std::string(32, 'a')).kind, ReplicaMap::Owner::Kind::kSelf);
  EXPECT_TRUE(map.self_tag().empty());
}

TEST(ReplicaMap, NamesThePeerThatOwnsATaggedId) {
  absl::StatusOr<ReplicaMap> map = ReplicaMap::Create(kSelf, {kSelf, kPeer});
  ASSERT_TRUE(map.ok()) << map.status();
  EXPECT_EQ(map->self_tag(), ReplicaTag(kSelf));
  EXPECT_EQ(map->self_address(), kSelf);
  const std::string random(32, 'f');

  const ReplicaMap::Owner peer = map->OwnerOf(ReplicaTag(kPeer) + "-" + random);
  EXPECT_EQ(peer.kind, ReplicaMap::Owner::Kind::kPeer);
  EXPECT_EQ(peer.address, kPeer);
  EXPECT_EQ(peer.tag, ReplicaTag(kPeer));

  EXPECT_EQ(map->OwnerOf(ReplicaTag(kSelf) + "-" + random).kind, ReplicaMap::Owner::Kind::kSelf);
  EXPECT_EQ(map->OwnerOf(random).kind, ReplicaMap::Owner::Kind::kSelf);  // pre-affinity id
  const ReplicaMap::Owner unknown = map->OwnerOf("00000000-" + random);
  EXPECT_EQ(unknown.kind, ReplicaMap::Owner::Kind::kUnknownTag);
  EXPECT_EQ(unknown.tag, "00000000");
}

TEST(ReplicaMap, RefusesBadAddresses) {
  EXPECT_EQ(ReplicaMap::Create("", {kPeer}).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(ReplicaMap::Create(kSelf, {""}).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(ReplicaMap::Create(kSelf, {"a b:1"}).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_TRUE(ReplicaMap::Create("", {}).ok());
}

TEST(VoServerOptions, AffinityAddressesMustBeHostAndPort) {
  VoServerOptions options;
  EXPECT_TRUE(options.Validate().ok());  // single replica: both empty
  options.peer_addresses = {kPeer};
  EXPECT_EQ(options.Validate().code(), absl::StatusCode::kInvalidArgument);  // no advertise
  options.advertise_address = kSelf;
  EXPECT_TRUE(options.Validate().ok()) << options.Validate();
  for (const char* bad : {"10.0.0.7", "10.0.0.7:0", ":50051", "10.0.0.7:99999"}) {
    SCOPED_TRACE(bad);
    options.advertise_address = bad;
    EXPECT_EQ(options.Validate().code(), absl::StatusCode::kInvalidArgument);
  }
  options.advertise_address = kSelf;
  options.peer_addresses = {kSelf, "10.0.0.8"};
  EXPECT_EQ(options.Validate().code(), absl::StatusCode::kInvalidArgument);
}

TEST(SessionRegistry, NewIdsCarryTheReplicaTag) {
  Metrics metrics;
  SessionRegistryOptions options;
  options.replica_tag = ReplicaTag(kSelf);
  SessionRegistry registry(options, &metrics, [] { return absl::Now(); });
  absl::StatusOr<std::string> id = registry.NewSessionId();
  ASSERT_TRUE(id.ok()) << id.status();
  EXPECT_EQ(SessionIdReplicaTag(*id), options.replica_tag);
}

TEST(ShortSessionId, SkipsTheReplicaTag) {
  EXPECT_EQ(ShortSessionId("0a1b2c3d-0123456789abcdef0123456789abcdef"), "01234567");
  EXPECT_EQ(ShortSessionId("0123456789abcdef0123456789abcdef"), "01234567");
}

std::string Owner(const grpc::ClientContext& context) {
  const auto& trailers = context.GetServerTrailingMetadata();
  const auto it = trailers.find(kOwnerMetadataKey);
  return it == trailers.end() ? std::string() : std::string(it->second.data(), it->second.size());
}

class AffinityServiceTest : public ::testing::Test {
 protected:
  static testing::HarnessOptions Options() {
    testing::HarnessOptions options;
    options.advertise_address = kSelf;
    options.peer_addresses = {kSelf, kPeer};
    return options;
  }

  testing::ServiceHarness harness_{Options()};
  const std::string peer_id_ = ReplicaTag(kPeer) + "-" + std::string(32, 'c');
};

TEST_F(AffinityServiceTest, CreatedSessionsCarryThisReplicasTag) {
  const std::string id = testing::CreateSampleSession(harness_.stub());
  EXPECT_EQ(SessionIdReplicaTag(id), ReplicaTag(kSelf));
  // Our own sessions are served here as always.
  grpc::ClientContext context;
  vo::v1::GetTrajectoryRequest request;
  request.set_session_id(id);
  vo::v1::GetTrajectoryResponse response;
  EXPECT_TRUE(harness_.stub().GetTrajectory(&context, request, &response).ok());
  EXPECT_EQ(Owner(context), "");
}

TEST_F(AffinityServiceTest, PeersSessionIsUnavailableNamingTheOwnerOnEveryCall) {
  {
    grpc::ClientContext context;
    vo::v1::GetTrajectoryRequest request;
    request.set_session_id(peer_id_);
    vo::v1::GetTrajectoryResponse response;
    const grpc::Status status = harness_.stub().GetTrajectory(&context, request, &response);
    EXPECT_EQ(status.error_code(), grpc::StatusCode::UNAVAILABLE);
    EXPECT_THAT(status.error_message(), ::testing::HasSubstr(kPeer));
    EXPECT_EQ(Owner(context), kPeer);
  }
  {
    grpc::ClientContext context;
    vo::v1::CloseSessionRequest request;
    request.set_session_id(peer_id_);
    vo::v1::CloseSessionResponse response;
    EXPECT_EQ(harness_.stub().CloseSession(&context, request, &response).error_code(),
              grpc::StatusCode::UNAVAILABLE);
    EXPECT_EQ(Owner(context), kPeer);
  }
  {
    grpc::ClientContext context;
    vo::v1::WatchSessionRequest request;
    request.set_session_id(peer_id_);
    auto reader = harness_.stub().WatchSession(&context, request);
    vo::v1::PoseUpdate update;
    EXPECT_FALSE(reader->Read(&update));
    EXPECT_EQ(reader->Finish().error_code(), grpc::StatusCode::UNAVAILABLE);
    EXPECT_EQ(Owner(context), kPeer);
  }
  {
    grpc::ClientContext context;
    auto stream = harness_.stub().Track(&context);
    vo::v1::Frame frame;
    frame.set_session_id(peer_id_);
    stream->Write(frame);
    stream->WritesDone();
    vo::v1::PoseUpdate update;
    EXPECT_FALSE(stream->Read(&update));
    EXPECT_EQ(stream->Finish().error_code(), grpc::StatusCode::UNAVAILABLE);
    EXPECT_EQ(Owner(context), kPeer);
  }
}

TEST_F(AffinityServiceTest, UnknownTagAndOwnTagStayNotFound) {
  for (const std::string& id :
       {"00000000-" + std::string(32, 'c'), ReplicaTag(kSelf) + "-" + std::string(32, 'c'),
        std::string(32, 'c')}) {
    SCOPED_TRACE(id);
    grpc::ClientContext context;
    vo::v1::GetTrajectoryRequest request;
    request.set_session_id(id);
    vo::v1::GetTrajectoryResponse response;
    const grpc::Status status = harness_.stub().GetTrajectory(&context, request, &response);
    EXPECT_EQ(status.error_code(), grpc::StatusCode::NOT_FOUND);
    EXPECT_EQ(Owner(context), "");
  }
}

}  // namespace
}  // namespace vo::server
