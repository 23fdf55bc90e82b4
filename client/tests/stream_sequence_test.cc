// StreamSequence against a fake vo.v1 server on a loopback port: the report,
// the score, the stats CSV and the session's lifetime around the stream.

#include "vo/client/stream_sequence.h"

#include <gmock/gmock.h>
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <memory>
#include <mutex>
#include <string>

#include "absl/strings/str_cat.h"

namespace vo::client {
namespace {

namespace v1 = ::vo::v1;
using ::testing::HasSubstr;

constexpr int kSampleFrames = 30;

// Accepts any session and answers each frame with a pose whose x is the
// frame index, or with a per-frame error for `error_frame`.
class FakeService final : public v1::VisualOdometry::Service {
 public:
  explicit FakeService(int error_frame = -1) : error_frame_(error_frame) {}

  grpc::Status CreateSession(grpc::ServerContext*, const v1::CreateSessionRequest* request,
                             v1::CreateSessionResponse* response) override {
    std::lock_guard<std::mutex> lock(mu_);
    ++num_created_;
    response->set_session_id("0123456789abcdef0123456789abcdef");
    *response->mutable_rectified_calibration() = request->calibration().rectified();
    return grpc::Status::OK;
  }

  grpc::Status CloseSession(grpc::ServerContext*, const v1::CloseSessionRequest*,
                            v1::CloseSessionResponse*) override {
    std::lock_guard<std::mutex> lock(mu_);
    ++num_closed_;
    return grpc::Status::OK;
  }

  grpc::Status Track(grpc::ServerContext*,
                     grpc::ServerReaderWriter<v1::PoseUpdate, v1::Frame>* stream) override {
    v1::Frame frame;
    while (stream->Read(&frame)) {
      v1::PoseUpdate update;
      update.set_frame_index(frame.frame_index());
      update.set_timestamp_ns(frame.timestamp_ns());
      if (static_cast<int>(frame.frame_index()) == error_frame_) {
        update.mutable_error()->set_code(3);
        update.mutable_error()->set_message("left image is 1x1, calibration expects 1241x376");
      } else {
        update.set_state(v1::TRACKING_STATE_TRACKING);
        update.mutable_world_from_cam()->mutable_rotation()->set_w(1.0);
        update.mutable_world_from_cam()->mutable_translation()->set_x(frame.frame_index());
      }
      if (!stream->Write(update)) break;
    }
    return grpc::Status::OK;
  }

  int num_created() {
    std::lock_guard<std::mutex> lock(mu_);
    return num_created_;
  }
  int num_closed() {
    std::lock_guard<std::mutex> lock(mu_);
    return num_closed_;
  }

 private:
  const int error_frame_;
  std::mutex mu_;
  int num_created_ = 0;
  int num_closed_ = 0;
};

class StreamSequenceTest : public ::testing::Test {
 protected:
  void Serve(int error_frame = -1) {
    service_ = std::make_unique<FakeService>(error_frame);
    grpc::ServerBuilder builder;
    int port = 0;
    builder.AddListeningPort("127.0.0.1:0", grpc::InsecureServerCredentials(), &port);
    builder.RegisterService(service_.get());
    server_ = builder.BuildAndStart();
    ASSERT_GT(port, 0);
    options_.channel.target = absl::StrCat("127.0.0.1:", port);
    options_.input.dir = std::string(VO_SOURCE_DIR) + "/tests/data/kitti00_sample";
    options_.stream.initial_backoff = absl::Milliseconds(1);
    options_.stream.max_reconnects = 0;
  }
  void TearDown() override {
    if (server_) server_->Shutdown();
  }

  std::unique_ptr<FakeService> service_;
  std::unique_ptr<grpc::Server> server_;
  StreamSequenceOptions options_;
};

TEST_F(StreamSequenceTest, ReportsEveryAnswerScoresItAndClosesTheSession) {
  Serve();
  const std::string dir = std::string(VO_BINARY_DIR) + "/test_tmp/stream_sequence";
  std::filesystem::create_directories(dir);
  options_.stats_csv_path = dir + "/stats.csv";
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
