// StreamBatch against a fake vo.v1 server on a loopback port: one pose file
// per sequence, the per-sequence score and the totals. Failover over real
// servers is tests/e2e/batch_failover_test.cc.

#include "vo/client/stream_batch.h"

#include <gmock/gmock.h>
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <string>

#include "fake_vo_service.h"

namespace vo::client {
namespace {

constexpr int kSampleFrames = 30;

class StreamBatchTest : public testing::FakeServerTest {
 protected:
  void Serve(int error_frame = -1) {
    // StreamBatch probes a server's health before its first sequence.
    grpc::EnableDefaultHealthCheckService(true);
    const std::string address = StartFakeServer(error_frame);
    const std::string sample = std::string(VO_SOURCE_DIR) + "/tests/data/kitti00_sample";
    options_.servers = {address};
    options_.sequences = {{"first", sample}, {"second", sample}};
    output_dir_ = TestDir() + "/poses";
    options_.output_dir = output_dir_;
    options_.stream.max_reconnects = 0;
  }

  StreamBatchOptions options_;
  std::string output_dir_;
};

TEST_F(StreamBatchTest, WritesOnePoseFilePerSequenceAndScoresEach) {
  Serve();
  int last_answered = 0;
  options_.on_progress = [&last_answered](int answered, int total_frames, int) {
    EXPECT_EQ(total_frames, 2 * kSampleFrames);
    last_answered = answered;
  };
  absl::StatusOr<StreamBatchReport> report = StreamBatch(options_);
  ASSERT_TRUE(report.ok()) << report.status();
  EXPECT_EQ(report->totals.sequences, 2);
  EXPECT_EQ(report->totals.failed, 0);
  EXPECT_EQ(report->totals.frames, 2 * kSampleFrames);
  EXPECT_EQ(last_answered, 2 * kSampleFrames);
  for (const BatchSequenceReport& sequence : report->sequences) {
    SCOPED_TRACE(sequence.name);
    EXPECT_TRUE(sequence.status.ok()) << sequence.status;
    EXPECT_EQ(sequence.output, output_dir_ + "/" + sequence.name + ".txt");
    EXPECT_TRUE(std::filesystem::exists(sequence.output));
    EXPECT_TRUE(sequence.evaluation.has_value());
  }
  EXPECT_EQ(service_->num_closed(), 2);
}

TEST_F(StreamBatchTest, RejectedFrameFailsTheSequenceWithoutAPoseFile) {
  Serve(/*error_frame=*/5);
  options_.sequences.resize(1);
  absl::StatusOr<StreamBatchReport> report = StreamBatch(options_);
  ASSERT_TRUE(report.ok()) << report.status();
  EXPECT_EQ(report->totals.failed, 1);
  EXPECT_THAT(report->sequences[0].status.message(), ::testing::HasSubstr("000005.png"));
  EXPECT_FALSE(std::filesystem::exists(report->sequences[0].output));
}

TEST_F(StreamBatchTest, MissingGroundTruthInTheGtFolderFailsBeforeAnySession) {
  Serve();
  options_.ground_truth_dir = output_dir_ + "/no_such_gt";
  EXPECT_FALSE(StreamBatch(options_).ok());
  EXPECT_EQ(service_->num_created(), 0);
}

}  // namespace
}  // namespace vo::client
