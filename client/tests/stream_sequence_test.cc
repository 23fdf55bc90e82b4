// StreamSequence against a fake vo.v1 server on a loopback port: the report,
// the score, the stats CSV and the session's lifetime around the stream.

#include "vo/client/stream_sequence.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <fstream>
#include <iterator>
#include <string>

#include "fake_vo_service.h"

namespace vo::client {
namespace {

using ::testing::HasSubstr;

constexpr int kSampleFrames = 30;

class StreamSequenceTest : public testing::FakeServerTest {
 protected:
  void Serve(int error_frame = -1) {
    const std::string address = StartFakeServer(error_frame);
    options_.channel.target = address;
    options_.input.dir = std::string(VO_SOURCE_DIR) + "/tests/data/kitti00_sample";
    options_.stream.initial_backoff = absl::Milliseconds(1);
    options_.stream.max_reconnects = 0;
  }

  StreamSequenceOptions options_;
};

TEST_F(StreamSequenceTest, ReportsEveryAnswerScoresItAndClosesTheSession) {
  Serve();
  options_.stats_csv_path = TestDir() + "/stats.csv";
  int started_with = 0;
  options_.on_start = [&started_with](int num_frames) { started_with = num_frames; };
  absl::StatusOr<StreamSequenceReport> report = StreamSequence(options_);
  ASSERT_TRUE(report.ok()) << report.status();
  EXPECT_EQ(started_with, kSampleFrames);
  EXPECT_EQ(report->run.num_frames, kSampleFrames);
  EXPECT_EQ(report->session_id, "0123456789abcdef0123456789abcdef");
  ASSERT_EQ(report->run.trajectory.size(), static_cast<size_t>(kSampleFrames));
  for (int i = 0; i < kSampleFrames; ++i) {
    EXPECT_EQ(report->run.trajectory[i].world_from_cam.translation.x(), i);
  }
  // The sample's own poses.txt is the ground truth.
  ASSERT_TRUE(report->run.ground_truth.has_value());
  EXPECT_TRUE(report->run.evaluation.has_value());
  std::ifstream csv(options_.stats_csv_path);
  const std::string text((std::istreambuf_iterator<char>(csv)), std::istreambuf_iterator<char>());
  EXPECT_EQ(std::count(text.begin(), text.end(), '\n'), kSampleFrames + 1);
  EXPECT_EQ(service_->num_closed(), 1);
}

TEST_F(StreamSequenceTest, RejectedFrameFailsNamingItsFileAndStillClosesTheSession) {
  Serve(/*error_frame=*/3);
  absl::StatusOr<StreamSequenceReport> report = StreamSequence(options_);
  ASSERT_FALSE(report.ok());
  EXPECT_EQ(report.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(report.status().message(), HasSubstr("frame 3"));
  EXPECT_THAT(report.status().message(), HasSubstr("000003.png"));
  EXPECT_EQ(service_->num_closed(), 1);
}

TEST_F(StreamSequenceTest, KeptSessionIsNotClosed) {
  Serve();
  options_.keep_session = true;
  ASSERT_TRUE(StreamSequence(options_).ok());
  EXPECT_EQ(service_->num_closed(), 0);
}

TEST_F(StreamSequenceTest, BadInputFailsBeforeTheServerIsContacted) {
  Serve();
  options_.input.dir = "/nonexistent/sequence";
  EXPECT_FALSE(StreamSequence(options_).ok());
  options_.input.dir = std::string(VO_SOURCE_DIR) + "/tests/data/kitti00_sample";
  options_.ground_truth_path = "/nonexistent/poses.txt";
  EXPECT_FALSE(StreamSequence(options_).ok());
  EXPECT_EQ(service_->num_created(), 0);
}

}  // namespace
}  // namespace vo::client
