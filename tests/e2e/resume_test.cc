// A stream whose connection dies mid-sequence resumes by itself: the final
// trajectory equals an unbroken in-process run, no frame is processed twice
// (server counters) and none is missing.

#include <gtest/gtest.h>

#include <atomic>
#include <string>
#include <vector>

#include "process_util.h"
#include "tcp_proxy.h"
#include "test_support.h"
#include "vo/client/run_sequence.h"
#include "vo/client/sequence_input.h"
#include "vo/client/stream_client.h"
#include "vo/client/vo_service_client.h"

namespace vo::e2e {
namespace {

using vo::client::ChannelOptions;
using vo::client::CreatedSession;
using vo::client::FrameEncoding;
using vo::client::SequenceInput;
using vo::client::StreamOptions;
using vo::client::StreamResult;
using vo::client::VoServiceClient;

SequenceInput OpenSample() {
  vo::client::SequenceInputOptions options;
  options.dir = vo::testing::RepoDataDir("kitti00_sample");
  absl::StatusOr<SequenceInput> input = SequenceInput::Open(options);
  EXPECT_TRUE(input.ok()) << input.status();
  return *std::move(input);
}

Trajectory InProcessRun(const SequenceInput& input) {
  vo::client::RunSequenceOptions options;
  options.input.dir = input.dir();
  absl::StatusOr<vo::client::RunReport> report = vo::client::RunSequence(options);
  EXPECT_TRUE(report.ok()) << report.status();
  return report.ok() ? report->trajectory : Trajectory();
}

void ExpectSameTrajectory(const StreamResult& result, const Trajectory& expected) {
  ASSERT_EQ(result.poses.size(), expected.size());
  for (size_t i = 0; i < expected.size(); ++i) {
    SCOPED_TRACE(i);
    const vo::client::PoseRecord& pose = result.poses[i];
    ASSERT_TRUE(pose.error.ok()) << pose.error;
    EXPECT_EQ(pose.frame_index, i);
    EXPECT_EQ(pose.result.timestamp_ns * 1e-9, expected[i].timestamp_s);
    EXPECT_EQ(pose.result.world_from_cam.rotation.coeffs(),
              expected[i].world_from_cam.rotation.coeffs());
    EXPECT_EQ(pose.result.world_from_cam.translation, expected[i].world_from_cam.translation);
  }
}

vo::v1::SessionInfo Info(VoServiceClient& client, const std::string& id) {
  absl::StatusOr<std::vector<vo::v1::SessionInfo>> sessions = client.ListSessions();
  EXPECT_TRUE(sessions.ok()) << sessions.status();
  for (const vo::v1::SessionInfo& s : *sessions) {
    if (s.session_id() == id) return s;
  }
  ADD_FAILURE() << "session not listed";
  return {};
}

class ResumeTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = vo::testing::MakeTempDir("e2e");
    server_ = std::make_unique<ServerProcess>(dir_, std::vector<std::string>{"--workers=2"});
    ASSERT_GT(server_->port(), 0);
    ChannelOptions direct;
    direct.target = server_->address();
    direct_ = VoServiceClient::Connect(direct);
    input_.emplace(OpenSample());
    expected_ = InProcessRun(*input_);
    ASSERT_EQ(expected_.size(), 30u);
  }

  CreatedSession NewSession(VoServiceClient& client) {
    absl::StatusOr<CreatedSession> session = client.CreateSession(
        vo::client::SessionSpecForSequence(*input_, StereoOdometryOptions(), "resume test"));
    EXPECT_TRUE(session.ok()) << session.status();
    return *session;
  }

  std::string dir_;
  std::unique_ptr<ServerProcess> server_;
  std::unique_ptr<VoServiceClient> direct_;
  std::optional<SequenceInput> input_;
  Trajectory expected_;
};

TEST_F(ResumeTest, KilledConnectionResumesWithoutLossOrDuplicates) {
  TcpProxy proxy(server_->port());
  ChannelOptions via_proxy;
  via_proxy.target = "127.0.0.1:" + std::to_string(proxy.port());
  std::unique_ptr<VoServiceClient> client = VoServiceClient::Connect(via_proxy);
  const CreatedSession session = NewSession(*client);

  std::unique_ptr<vo::client::FrameSource> source =
      vo::client::MakeSequenceFrameSource(&*input_, FrameEncoding::kPng);
  StreamOptions options;
  options.initial_backoff = absl::Milliseconds(50);
  // Cut the connection twice, from the gRPC thread that got the answer.
  options.on_pose = [&proxy](const vo::client::PoseRecord& pose) {
    if (!pose.replayed && (pose.frame_index == 8 || pose.frame_index == 19)) proxy.SeverAll();
  };
  absl::StatusOr<StreamResult> result = StreamFrames(*client, session.id, *source, options);
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_GE(result->num_reconnects, 2);
  EXPECT_GE(proxy.connections_accepted(), 2);
  ExpectSameTrajectory(*result, expected_);

  const vo::v1::SessionInfo info = Info(*direct_, session.id);
  EXPECT_EQ(info.frames_processed(), 30u) << "a frame was processed twice or never";
  EXPECT_EQ(info.frames_replayed(), static_cast<uint64_t>(result->num_replayed));
  EXPECT_EQ(info.frames_rejected(), 0u);
  EXPECT_EQ(info.last_frame_index(), 29u);
}

TEST_F(ResumeTest, CancelledStreamResumesAndReplaysWhatTheServerHad) {
  const CreatedSession session = NewSession(*direct_);
  std::unique_ptr<vo::client::FrameSource> source =
      vo::client::MakeSequenceFrameSource(&*input_, FrameEncoding::kRaw);
  StreamOptions options;
  options.window = 4;
  std::atomic<int> drops{0};
  options.drop_link_after = [&drops](int answers) {
    if ((answers == 5 || answers == 17) && drops < 2) {
      ++drops;
      return true;
    }
    return false;
  };
  absl::StatusOr<StreamResult> result = StreamFrames(*direct_, session.id, *source, options);
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->num_reconnects, 2);
  ExpectSameTrajectory(*result, expected_);
  const vo::v1::SessionInfo info = Info(*direct_, session.id);
  EXPECT_EQ(info.frames_processed(), 30u);
  EXPECT_EQ(info.frames_replayed(), static_cast<uint64_t>(result->num_replayed));

  // The stored trajectory is the same one, and it can be fetched.
  absl::StatusOr<vo::v1::GetTrajectoryResponse> stored = direct_->GetTrajectory(session.id);
  ASSERT_TRUE(stored.ok()) << stored.status();
  absl::StatusOr<Trajectory> trajectory = vo::client::TrajectoryFromProto(*stored);
  ASSERT_TRUE(trajectory.ok());
  ASSERT_EQ(trajectory->size(), 30u);
  EXPECT_EQ(FormatTrajectory(*trajectory, TrajectoryFormat::kKitti),
            FormatTrajectory(expected_, TrajectoryFormat::kKitti));
}

}  // namespace
}  // namespace vo::e2e
