#include "session_registry.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <memory>
#include <set>
#include <string>

#include "session.h"
#include "vo/core/stereo_odometry.h"
#include "worker_pool.h"

namespace vo::server {
namespace {

StereoRig SmallRig() {
  StereoRig rig;
  rig.fx = rig.fy = 400.0;
  rig.cx = 160.0;
  rig.cy = 120.0;
  rig.baseline_m = 0.5;
  rig.image_size = cv::Size(320, 240);
  return rig;
}

class SessionRegistryTest : public ::testing::Test {
 protected:
  SessionRegistryTest()
      : registry_(SessionRegistryOptions{2, absl::Seconds(30)}, &metrics_,
                  [this] { return now_; }) {}

  std::shared_ptr<Session> NewSession() {
    absl::StatusOr<std::string> id = registry_.NewSessionId();
    EXPECT_TRUE(id.ok());
    SessionConfig config;
    config.rig = SmallRig();
    config.input_size = config.rig.image_size;
    auto engine = StereoOdometry::Create(config.rig);
    EXPECT_TRUE(engine.ok()) << engine.status();
    return std::make_shared<Session>(*id, config, *std::move(engine), &pool_, &metrics_,
                                     [this] { return now_; });
  }

  absl::Time now_ = absl::FromUnixSeconds(1700000000);
  Metrics metrics_;
  WorkerPool pool_{1};
  SessionRegistry registry_;
};

TEST(GenerateSessionId, Is128RandomBitsInHex) {
  std::set<std::string> ids;
  for (int i = 0; i < 1000; ++i) {
    absl::StatusOr<std::string> id = GenerateSessionId();
    ASSERT_TRUE(id.ok());
    EXPECT_THAT(*id, ::testing::MatchesRegex("[0-9a-f]{32}"));
    ids.insert(*id);
  }
  EXPECT_EQ(ids.size(), 1000u);
}

TEST_F(SessionRegistryTest, LimitIsResourceExhaustedAndCloseFreesASlot) {
  std::shared_ptr<Session> a = NewSession();
  ASSERT_TRUE(registry_.Insert(a).ok());
  ASSERT_TRUE(registry_.Insert(NewSession()).ok());
  EXPECT_EQ(registry_.CheckCapacity().code(), absl::StatusCode::kResourceExhausted);
  EXPECT_EQ(registry_.Insert(NewSession()).code(), absl::StatusCode::kResourceExhausted);
  absl::StatusOr<std::shared_ptr<Session>> removed = registry_.Remove(a->id());
  ASSERT_TRUE(removed.ok());
  EXPECT_TRUE((*removed)->closed());
  EXPECT_TRUE(registry_.CheckCapacity().ok());
  EXPECT_EQ(registry_.Get(a->id()).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(registry_.Remove(a->id()).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(metrics_.active_sessions(), 1);
}

TEST_F(SessionRegistryTest, ListIsOldestFirst) {
  std::shared_ptr<Session> a = NewSession();
  std::shared_ptr<Session> b = NewSession();
  ASSERT_TRUE(registry_.Insert(a).ok());
  ASSERT_TRUE(registry_.Insert(b).ok());
  const std::vector<std::shared_ptr<Session>> list = registry_.List();
  ASSERT_EQ(list.size(), 2u);
  EXPECT_EQ(list[0]->id(), a->id());
  EXPECT_EQ(list[1]->id(), b->id());
}

TEST_F(SessionRegistryTest, IdleSessionsAreEvictedAndFreed) {
  std::shared_ptr<Session> idle = NewSession();
  std::shared_ptr<Session> streaming = NewSession();
  const std::string idle_id = idle->id();
  std::weak_ptr<Session> idle_weak = idle;
  ASSERT_TRUE(registry_.Insert(std::move(idle)).ok());
  ASSERT_TRUE(registry_.Insert(streaming).ok());
  streaming->AttachStream();  // an open stream keeps a session alive

  now_ += absl::Seconds(29);
  EXPECT_EQ(registry_.EvictIdle(now_), 0);
  now_ += absl::Seconds(1);
  EXPECT_EQ(registry_.EvictIdle(now_), 1);
  EXPECT_EQ(registry_.Get(idle_id).status().code(), absl::StatusCode::kNotFound);
  EXPECT_TRUE(idle_weak.expired()) << "the evicted session's memory is freed";
  EXPECT_TRUE(registry_.Get(streaming->id()).ok());

  streaming->DetachStream();  // activity: the idle clock restarts now
  now_ += absl::Seconds(29);
  EXPECT_EQ(registry_.EvictIdle(now_), 0);
  now_ += absl::Seconds(1);
  EXPECT_EQ(registry_.EvictIdle(now_), 1);
  EXPECT_TRUE(streaming->closed());
  EXPECT_EQ(registry_.size(), 0u);
}

TEST_F(SessionRegistryTest, DrainingRefusesNewSessions) {
  registry_.StartDraining();
  EXPECT_TRUE(registry_.draining());
  EXPECT_EQ(registry_.CheckCapacity().code(), absl::StatusCode::kUnavailable);
  EXPECT_EQ(registry_.Insert(NewSession()).code(), absl::StatusCode::kUnavailable);
}

}  // namespace
}  // namespace vo::server
