#include "metrics.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <httplib.h>

#include <string>

namespace vo::server {
namespace {

using ::testing::HasSubstr;

TEST(Metrics, RendersCountersAndCumulativeHistograms) {
  Metrics metrics;
  metrics.SessionCreated();
  metrics.SessionCreated();
  metrics.SessionEnded(SessionEndReason::kEvicted);
  metrics.FrameProcessed(TrackingState::kTracking);
  metrics.FrameProcessed(TrackingState::kTracking);
  metrics.FrameProcessed(TrackingState::kLost);
  metrics.FrameReplayed();
  metrics.FrameRejected(absl::StatusCode::kInvalidArgument);
  metrics.SessionCreateFailed(absl::StatusCode::kResourceExhausted);
  metrics.ObserveStageMs(Stage::kDecode, 3.0);     // <= 5 ms bucket
  metrics.ObserveStageMs(Stage::kDecode, 40.0);    // <= 50 ms bucket
  metrics.ObserveStageMs(Stage::kDecode, 9000.0);  // only +Inf

  const std::string text = metrics.RenderPrometheus();
  EXPECT_THAT(text, HasSubstr("vo_sessions_active 1\n"));
  EXPECT_THAT(text, HasSubstr("vo_sessions_created_total 2\n"));
  EXPECT_THAT(text, HasSubstr("vo_sessions_ended_total{reason=\"evicted\"} 1\n"));
  EXPECT_THAT(text, HasSubstr("vo_frames_processed_total{state=\"tracking\"} 2\n"));
  EXPECT_THAT(text, HasSubstr("vo_frames_processed_total{state=\"lost\"} 1\n"));
  EXPECT_THAT(text, HasSubstr("vo_frames_replayed_total 1\n"));
  EXPECT_THAT(text, HasSubstr("vo_frame_errors_total{code=\"INVALID_ARGUMENT\"} 1\n"));
  EXPECT_THAT(text, HasSubstr("vo_session_create_errors_total{code=\"RESOURCE_EXHAUSTED\"} 1\n"));
  EXPECT_THAT(text, HasSubstr("# TYPE vo_stage_duration_seconds histogram\n"));
  EXPECT_THAT(text,
              HasSubstr("vo_stage_duration_seconds_bucket{stage=\"decode\",le=\"0.0025\"} 0\n"));
  EXPECT_THAT(text,
              HasSubstr("vo_stage_duration_seconds_bucket{stage=\"decode\",le=\"0.005\"} 1\n"));
  EXPECT_THAT(text,
              HasSubstr("vo_stage_duration_seconds_bucket{stage=\"decode\",le=\"0.05\"} 2\n"));
  EXPECT_THAT(text, HasSubstr("vo_stage_duration_seconds_bucket{stage=\"decode\",le=\"5\"} 2\n"));
  EXPECT_THAT(text,
              HasSubstr("vo_stage_duration_seconds_bucket{stage=\"decode\",le=\"+Inf\"} 3\n"));
  EXPECT_THAT(text, HasSubstr("vo_stage_duration_seconds_count{stage=\"decode\"} 3\n"));
  EXPECT_THAT(text, HasSubstr("vo_stage_duration_seconds_sum{stage=\"decode\"} 9.043\n"));
}

TEST(SplitHostPort, ParsesAndRejects) {
  std::string host;
  int port = -1;
  ASSERT_TRUE(SplitHostPort("127.0.0.1:9090", &host, &port).ok());
  EXPECT_EQ(host, "127.0.0.1");
  EXPECT_EQ(port, 9090);
  ASSERT_TRUE(SplitHostPort("[::1]:0", &host, &port).ok());
  EXPECT_EQ(host, "::1");
  EXPECT_EQ(port, 0);
  EXPECT_EQ(SplitHostPort("localhost", &host, &port).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(SplitHostPort("h:70000", &host, &port).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(SplitHostPort("h:", &host, &port).code(), absl::StatusCode::kInvalidArgument);
}

TEST(MetricsHttpServer, ServesPrometheusTextOnLoopback) {
  Metrics metrics;
  metrics.FrameReplayed();
  absl::StatusOr<std::unique_ptr<MetricsHttpServer>> server =
      MetricsHttpServer::Start("127.0.0.1:0", &metrics);
  ASSERT_TRUE(server.ok()) << server.status();
  ASSERT_GT((*server)->port(), 0);
  httplib::Client client("127.0.0.1", (*server)->port());
  const httplib::Result result = client.Get("/metrics");
  ASSERT_TRUE(result);
  EXPECT_EQ(result->status, 200);
  EXPECT_THAT(result->get_header_value("Content-Type"), HasSubstr("text/plain; version=0.0.4"));
  EXPECT_THAT(result->body, HasSubstr("vo_frames_replayed_total 1\n"));
  const httplib::Result missing = client.Get("/other");
  ASSERT_TRUE(missing);
  EXPECT_EQ(missing->status, 404);
}

}  // namespace
}  // namespace vo::server
