// Session affinity with two real replicas (A and B), each advertising its
// own 127.0.0.1 port and knowing both: a session created on A and reached
// through B is redirected to A (UNAVAILABLE + trailing metadata x-vo-owner),
// and the client library and vo_client follow the redirect by themselves,
// with the same result as talking to A directly.

#include <arpa/inet.h>
#include <gmock/gmock.h>
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "process_util.h"
#include "test_support.h"
#include "vo/client/run_sequence.h"
#include "vo/client/sequence_input.h"
#include "vo/client/stream_client.h"
#include "vo/client/vo_service_client.h"

namespace vo::e2e {
namespace {

using vo::client::ChannelOptions;
using vo::client::CreatedSession;
using vo::client::SequenceInput;
using vo::client::StreamOptions;
using vo::client::StreamResult;
using vo::client::VoServiceClient;

// Free loopback ports for servers that must know their address before they
// start (--advertise_address): bind to port 0, read the port, close. Both
// sockets are open at once so the ports differ. Another process could take
// a port in between; on a test machine that is rare enough, and the server
// then fails to start loudly instead of misbehaving.
std::vector<int> PickFreePorts(int n) {
  std::vector<int> fds, ports;
  for (int i = 0; i < n; ++i) {
    const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in addr{};
    addr.sin_family = AF_INET;
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    addr.sin_port = 0;
    socklen_t len = sizeof(addr);
    EXPECT_EQ(::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)), 0);
    EXPECT_EQ(::getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len), 0);
    fds.push_back(fd);
    ports.push_back(ntohs(addr.sin_port));
  }
  for (int fd : fds) ::close(fd);
  return ports;
}

std::string OwnerOf(const grpc::ClientContext& context) {
  const auto& trailers = context.GetServerTrailingMetadata();
  const auto it = trailers.find(vo::client::kOwnerMetadataKey);
  return it == trailers.end() ? std::string() : std::string(it->second.data(), it->second.size());
}

class SessionAffinityTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = vo::testing::MakeTempDir("e2e");
    const std::vector<int> ports = PickFreePorts(2);
    a_address_ = absl::StrCat("127.0.0.1:", ports[0]);
    b_address_ = absl::StrCat("127.0.0.1:", ports[1]);
    const std::string peers = absl::StrCat("--peer_addresses=", a_address_, ",", b_address_);
    a_ = std::make_unique<ServerProcess>(
        dir_,
        std::vector<std::string>{"--listen=" + a_address_, "--advertise_address=" + a_address_,
                                 peers, "--workers=2"},
        "a");
    b_ = std::make_unique<ServerProcess>(
        dir_,
        std::vector<std::string>{"--listen=" + b_address_, "--advertise_address=" + b_address_,
                                 peers, "--workers=2"},
        "b");
    ASSERT_EQ(a_->address(), a_address_) << a_->Log();
    ASSERT_EQ(b_->address(), b_address_) << b_->Log();

    vo::client::SequenceInputOptions input;
    input.dir = vo::testing::RepoDataDir("kitti00_sample");
    absl::StatusOr<SequenceInput> opened = SequenceInput::Open(input);
    ASSERT_TRUE(opened.ok()) << opened.status();
    input_.emplace(*std::move(opened));
  }

  std::unique_ptr<VoServiceClient> Connect(const std::string& address) {
    ChannelOptions options;
    options.target = address;
    return VoServiceClient::Connect(options);
  }

  CreatedSession NewSessionOn(VoServiceClient& client) {
    absl::StatusOr<CreatedSession> session = client.CreateSession(
        vo::client::SessionSpecForSequence(*input_, StereoOdometryOptions(), "affinity test"));
    EXPECT_TRUE(session.ok()) << session.status();
    return session.ok() ? *session : CreatedSession();
  }

  absl::StatusOr<StreamResult> Stream(VoServiceClient& client, const std::string& id) {
    std::unique_ptr<vo::client::FrameSource> source =
        vo::client::MakeSequenceFrameSource(&*input_, vo::client::FrameEncoding::kPng);
    return StreamFrames(client, id, *source, StreamOptions());
  }

  std::string dir_;
  std::string a_address_;
  std::string b_address_;
  std::unique_ptr<ServerProcess> a_;
  std::unique_ptr<ServerProcess> b_;
  std::optional<SequenceInput> input_;
};

TEST_F(SessionAffinityTest, IdsCarryTheOwnersTagAndBNamesAAsOwner) {
  std::unique_ptr<VoServiceClient> a = Connect(a_address_);
  std::unique_ptr<VoServiceClient> b = Connect(b_address_);
  const std::string on_a = NewSessionOn(*a).id;
  const std::string on_b = NewSessionOn(*b).id;
  EXPECT_THAT(on_a, ::testing::MatchesRegex("[0-9a-f]{8}-[0-9a-f]{32}"));
  EXPECT_THAT(on_b, ::testing::MatchesRegex("[0-9a-f]{8}-[0-9a-f]{32}"));
  EXPECT_NE(on_a.substr(0, 8), on_b.substr(0, 8)) << "each replica has its own tag";

  // B's raw answer, without the library's redirect handling.
  std::shared_ptr<grpc::Channel> channel =
      grpc::CreateChannel(b_address_, grpc::InsecureChannelCredentials());
  std::unique_ptr<vo::v1::VisualOdometry::Stub> stub = vo::v1::VisualOdometry::NewStub(channel);
  {
    grpc::ClientContext context;
    vo::v1::GetTrajectoryRequest request;
    request.set_session_id(on_a);
    vo::v1::GetTrajectoryResponse response;
    const grpc::Status status = stub->GetTrajectory(&context, request, &response);
    EXPECT_EQ(status.error_code(), grpc::StatusCode::UNAVAILABLE);
    EXPECT_THAT(status.error_message(), ::testing::HasSubstr(a_address_));
    EXPECT_EQ(OwnerOf(context), a_address_);
  }
  {
    grpc::ClientContext context;
    auto stream = stub->Track(&context);
    vo::v1::Frame frame;
    frame.set_session_id(on_a);
    stream->Write(frame);
    stream->WritesDone();
    vo::v1::PoseUpdate update;
    EXPECT_FALSE(stream->Read(&update));
    EXPECT_EQ(stream->Finish().error_code(), grpc::StatusCode::UNAVAILABLE);
    EXPECT_EQ(OwnerOf(context), a_address_);
  }
  {
    // A tag neither replica has: NOT_FOUND, and no owner to go to.
    grpc::ClientContext context;
    vo::v1::GetTrajectoryRequest request;
    request.set_session_id("00000000-" + on_a.substr(9));
    vo::v1::GetTrajectoryResponse response;
    EXPECT_EQ(stub->GetTrajectory(&context, request, &response).error_code(),
              grpc::StatusCode::NOT_FOUND);
    EXPECT_EQ(OwnerOf(context), "");
  }
  // B's own session is B's, as always.
  grpc::ClientContext context;
  vo::v1::GetTrajectoryRequest request;
  request.set_session_id(on_b);
  vo::v1::GetTrajectoryResponse response;
  EXPECT_TRUE(stub->GetTrajectory(&context, request, &response).ok());
}

TEST_F(SessionAffinityTest, StreamThroughBIsRedirectedToAAndMatchesADirectRun) {
  std::unique_ptr<VoServiceClient> a = Connect(a_address_);
  std::unique_ptr<VoServiceClient> b = Connect(b_address_);

  // Reference: a session streamed to A directly.
  const std::string direct_id = NewSessionOn(*a).id;
  absl::StatusOr<StreamResult> direct = Stream(*a, direct_id);
  ASSERT_TRUE(direct.ok()) << direct.status();
  EXPECT_EQ(direct->num_redirects, 0);

  // The same sequence to a session on A, through B.
  const std::string id = NewSessionOn(*a).id;
  absl::StatusOr<StreamResult> via_b = Stream(*b, id);
  ASSERT_TRUE(via_b.ok()) << via_b.status();
  EXPECT_EQ(via_b->num_redirects, 1);
  EXPECT_EQ(b->RedirectedTarget(id), a_address_);
  ASSERT_EQ(via_b->poses.size(), direct->poses.size());
  ASSERT_EQ(via_b->poses.size(), 30u);
  for (size_t i = 0; i < direct->poses.size(); ++i) {
    SCOPED_TRACE(i);
    ASSERT_TRUE(via_b->poses[i].error.ok()) << via_b->poses[i].error;
    EXPECT_EQ(via_b->poses[i].frame_index, i);
    EXPECT_FALSE(via_b->poses[i].replayed);
    EXPECT_EQ(via_b->poses[i].result.world_from_cam.rotation.coeffs(),
              direct->poses[i].result.world_from_cam.rotation.coeffs());
    EXPECT_EQ(via_b->poses[i].result.world_from_cam.translation,
              direct->poses[i].result.world_from_cam.translation);
  }

  // Every frame ran on A, once; B holds nothing.
  absl::StatusOr<std::vector<vo::v1::SessionInfo>> on_a = a->ListSessions();
  ASSERT_TRUE(on_a.ok()) << on_a.status();
  bool listed = false;
  for (const vo::v1::SessionInfo& s : *on_a) {
    if (s.session_id() != id) continue;
    listed = true;
    EXPECT_EQ(s.frames_processed(), 30u);
    EXPECT_EQ(s.frames_replayed(), 0u);
  }
  EXPECT_TRUE(listed);
  absl::StatusOr<std::vector<vo::v1::SessionInfo>> on_b = b->ListSessions();
  ASSERT_TRUE(on_b.ok()) << on_b.status();
  EXPECT_TRUE(on_b->empty());

  // GetTrajectory through a fresh client of B is redirected too and equals A's answer.
  std::unique_ptr<VoServiceClient> fresh = Connect(b_address_);
  absl::StatusOr<vo::v1::GetTrajectoryResponse> through_b =
      fresh->GetTrajectory(id, vo::v1::TRAJECTORY_FORMAT_KITTI);
  ASSERT_TRUE(through_b.ok()) << through_b.status();
  absl::StatusOr<vo::v1::GetTrajectoryResponse> from_a =
      a->GetTrajectory(id, vo::v1::TRAJECTORY_FORMAT_KITTI);
  ASSERT_TRUE(from_a.ok()) << from_a.status();
  EXPECT_EQ(through_b->text(), from_a->text());
  EXPECT_EQ(through_b->poses_size(), 30);

  // CloseSession through B closes it on A.
  absl::StatusOr<vo::v1::SessionInfo> closed = Connect(b_address_)->CloseSession(id);
  ASSERT_TRUE(closed.ok()) << closed.status();
  EXPECT_EQ(closed->frames_processed(), 30u);
  EXPECT_EQ(a->GetTrajectory(id).status().code(), absl::StatusCode::kNotFound);
}

TEST_F(SessionAffinityTest, VoClientWatchThroughBFollowsTheSessionToA) {
  std::unique_ptr<VoServiceClient> a = Connect(a_address_);
  const std::string id = NewSessionOn(*a).id;
  absl::StatusOr<StreamResult> streamed = Stream(*a, id);
  ASSERT_TRUE(streamed.ok()) << streamed.status();

  auto watch = [&](const std::string& server, const std::string& tag) {
    return RunCommand({VO_CLIENT_BINARY, "watch", "--server=" + server, "--session=" + id,
                       "--from_frame=0", "--max_poses=30", "--json"},
                      dir_, tag, absl::Seconds(60));
  };
  const CommandResult direct = watch(a_address_, "watch_a");
  ASSERT_EQ(direct.exit_code, 0) << direct.err;
  const CommandResult via_b = watch(b_address_, "watch_b");
  ASSERT_EQ(via_b.exit_code, 0) << via_b.err;
  EXPECT_EQ(via_b.out, direct.out);
  EXPECT_EQ(JsonNumberField(LastLine(via_b.out), "frames"), 30) << via_b.out;
  // Logged at WARNING, naming where it went.
  EXPECT_THAT(via_b.err, ::testing::HasSubstr("reconnecting there")) << via_b.err;
  EXPECT_THAT(via_b.err, ::testing::HasSubstr(a_address_)) << via_b.err;
  EXPECT_THAT(direct.err, ::testing::Not(::testing::HasSubstr("reconnecting there")));
}

}  // namespace
}  // namespace vo::e2e
