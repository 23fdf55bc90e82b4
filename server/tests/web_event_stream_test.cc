// WebEventStream without HTTP: a cursor over a session's stored poses that
// waits for new ones, and ends once a closed session has sent everything.
#include "web_event_stream.h"

#include <gtest/gtest.h>

#include <memory>
#include <string>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "metrics.h"
#include "service_harness.h"
#include "worker_pool.h"

namespace vo::server {
namespace {

// A session holding `num_poses` stored poses (as after a restart), no engine
// run needed.
std::shared_ptr<Session> SessionWithPoses(WorkerPool* pool, Metrics* metrics, int num_poses) {
  SessionConfig config;
  config.rig = testing::Sample().rig();
  config.input_size = config.rig.image_size;
  config.options.num_threads = 1;
  absl::StatusOr<std::unique_ptr<StereoOdometry>> engine =
      StereoOdometry::Create(config.rig, config.options);
  EXPECT_TRUE(engine.ok()) << engine.status();
  auto session = std::make_shared<Session>("web-test", config, *std::move(engine), pool, metrics,
                                           [] { return absl::Now(); });
  std::vector<TrajectoryEntry> entries(num_poses);
  for (int i = 0; i < num_poses; ++i) {
    entries[i].frame_index = static_cast<uint64_t>(i);
    entries[i].result.state = TrackingState::kTracking;
    entries[i].result.timestamp_ns = i * 100;
  }
  EXPECT_TRUE(session->RestoreCheckpoint(entries, "").ok());
  return session;
}

int CountEvents(const std::string& text) {
  int n = 0;
  for (size_t at = 0; (at = text.find("\ndata: {", at)) != std::string::npos; ++at) ++n;
  return n;
}

TEST(WebEventStream, SendsStoredPosesInBoundedBatchesFromTheCursor) {
  WorkerPool pool(1);
  Metrics metrics;
  std::shared_ptr<Session> session = SessionWithPoses(&pool, &metrics, 10);
  WebEventStream stream(session, /*from_frame=*/3);
  stream.Attach();
  EXPECT_EQ(session->Info().num_watchers, 1);
  std::string out;
  ASSERT_TRUE(stream.NextEvents(4, absl::ZeroDuration(), &out));
  EXPECT_EQ(CountEvents(out), 4);
  EXPECT_TRUE(absl::StartsWith(out, "id: 3\ndata: {\"frameIndex\":\"3\"")) << out.substr(0, 80);
  out.clear();
  ASSERT_TRUE(stream.NextEvents(100, absl::ZeroDuration(), &out));
  EXPECT_EQ(CountEvents(out), 3);  // frames 7, 8, 9
  EXPECT_TRUE(absl::StrContains(out, "id: 9\n"));
  stream.Detach();
  EXPECT_EQ(session->Info().num_watchers, 0);
}

TEST(WebEventStream, WaitsWhenCaughtUpAndEndsWhenTheClosedSessionIsSent) {
  WorkerPool pool(1);
  Metrics metrics;
  std::shared_ptr<Session> session = SessionWithPoses(&pool, &metrics, 2);
  WebEventStream stream(session, 0);
  stream.Attach();
  std::string out;
  ASSERT_TRUE(stream.NextEvents(10, absl::ZeroDuration(), &out));
  EXPECT_EQ(CountEvents(out), 2);
  out.clear();
  const absl::Time start = absl::Now();
  ASSERT_TRUE(stream.NextEvents(10, absl::Milliseconds(50), &out));
  EXPECT_TRUE(out.empty());
  EXPECT_GE(absl::Now() - start, absl::Milliseconds(40));
  session->Close();
  EXPECT_FALSE(stream.NextEvents(10, absl::Seconds(5), &out));
  EXPECT_TRUE(out.empty());
}

}  // namespace
}  // namespace vo::server
