#include "checkpoint_store.h"

#include <fcntl.h>
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

#include <fstream>
#include <string>

#include "absl/time/time.h"
#include "checkpoint_test_support.h"
#include "test_support.h"

namespace vo::server {
namespace {

using testing::ExpectSameEntry;

const char kId[] = "0123456789abcdef0123456789abcdef";
const char kOtherId[] = "fedcba9876543210fedcba9876543210";

TrajectoryEntry MakeEntry(uint64_t index) {
  TrajectoryEntry e;
  e.frame_index = index;
  e.result.timestamp_ns = 100000000 * static_cast<int64_t>(index) + 7;
  e.result.state = index == 0 ? TrackingState::kInitializing : TrackingState::kTracking;
  e.result.prev_from_curr =
      Rigid3d(Eigen::Quaterniond(Eigen::AngleAxisd(0.01 * index, Eigen::Vector3d::UnitY())),
              Eigen::Vector3d(0.01, -0.02, 0.9 + 1e-9 * index));
  e.result.world_from_cam.translation = Eigen::Vector3d(0, 0, 0.9 * index);
  e.result.num_features = 1500 + static_cast<int>(index);
  e.result.num_stereo_matches = 1200;
  e.result.num_temporal_matches = 1000;
  e.result.num_inliers = 900;
  e.result.reprojection_rmse_px = 0.31;
  e.result.disparity_offset_px = -0.125;
  e.result.radial_k1 = -0.0061;
  e.result.is_keyframe = index % 2 == 0;
  e.result.message = index == 3 ? "only 4 temporal matches (need 12)" : "";
  e.result.timings.total_ms = 8.5;
  e.timings.decode_ms = 3.25;
  return e;
}

v1::CreateSessionRequest MakeRequest() {
  v1::CreateSessionRequest request;
  request.set_label("robot-7");
  request.mutable_calibration()->mutable_rectified()->set_fx(718.856);
  return request;
}

void AppendToFile(const std::string& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::app);
  out << bytes;
}

TEST(TrajectoryRecord, RoundTripsEveryFieldAndRejectsDamage) {
  const TrajectoryEntry e = MakeEntry(3);
  const std::string record = EncodeTrajectoryEntry(e);
  absl::string_view view = record;
  TrajectoryEntry decoded;
  ASSERT_TRUE(DecodeTrajectoryEntry(&view, &decoded));
  EXPECT_TRUE(view.empty());
  ExpectSameEntry(decoded, e);

  for (size_t cut : {size_t{0}, size_t{3}, size_t{8}, record.size() / 2, record.size() - 1}) {
    absl::string_view torn(record.data(), cut);
    EXPECT_FALSE(DecodeTrajectoryEntry(&torn, &decoded)) << "cut at " << cut;
    EXPECT_EQ(torn.size(), cut) << "a failed decode must not consume";
  }
  for (size_t at : {size_t{0}, size_t{5}, size_t{20}, record.size() - 3}) {
    std::string flipped = record;
    flipped[at] ^= 0x10;
    absl::string_view v = flipped;
    EXPECT_FALSE(DecodeTrajectoryEntry(&v, &decoded)) << "flip at " << at;
  }
}

class CheckpointStoreTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = vo::testing::MakeTempDir("checkpoint") + "/store";
    auto store = CheckpointStore::Open(dir_, absl::Seconds(1));
    ASSERT_TRUE(store.ok()) << store.status();
    store_ = *std::move(store);
  }
  std::string dir_;
  std::unique_ptr<CheckpointStore> store_;
};

TEST_F(CheckpointStoreTest, StoredSessionsLoadWithTheirFramesAndLastState) {
  ASSERT_TRUE(store_->AddSession(kId, "alice", MakeRequest()).ok());
  ASSERT_TRUE(store_->AddSession(kOtherId, "bob", MakeRequest()).ok());
  for (uint64_t i = 0; i < 4; ++i) {
    ASSERT_TRUE(store_->SaveFrame(kId, MakeEntry(i), "state after " + std::to_string(i)).ok());
  }
  EXPECT_EQ(store_->SaveFrame("0000", MakeEntry(0), "x").code(), absl::StatusCode::kNotFound);
  store_.reset();  // the process ends

  auto reopened = CheckpointStore::Open(dir_, absl::Seconds(1));
  ASSERT_TRUE(reopened.ok());
  auto sessions = (*reopened)->LoadAll();
  ASSERT_EQ(sessions.size(), 2u);
  ASSERT_TRUE(sessions[0].ok()) << sessions[0].status();
  const auto& a = *sessions[0];
  EXPECT_EQ(a.id, kId);
  EXPECT_EQ(a.principal, "alice");
  EXPECT_EQ(a.request.label(), "robot-7");
  EXPECT_EQ(a.request.calibration().rectified().fx(), 718.856);
  EXPECT_EQ(a.engine_state, "state after 3");
  ASSERT_EQ(a.trajectory.size(), 4u);
  for (uint64_t i = 0; i < 4; ++i) ExpectSameEntry(a.trajectory[i], MakeEntry(i));
  ASSERT_TRUE(sessions[1].ok());
  EXPECT_EQ(sessions[1]->principal, "bob");
  EXPECT_TRUE(sessions[1]->trajectory.empty());
  EXPECT_TRUE(sessions[1]->engine_state.empty());

  // Loaded sessions keep appending.
  ASSERT_TRUE((*reopened)->SaveFrame(kId, MakeEntry(4), "state after 4").ok());
  auto again = (*reopened)->LoadAll();
  ASSERT_TRUE(again[0].ok());
  EXPECT_EQ(again[0]->trajectory.size(), 5u);
  EXPECT_EQ(again[0]->engine_state, "state after 4");
}

TEST_F(CheckpointStoreTest, ACrashBetweenAppendAndStateOrMidRecordLosesOnlyTheUnfinishedFrame) {
  ASSERT_TRUE(store_->AddSession(kId, "alice", MakeRequest()).ok());
  for (uint64_t i = 0; i < 3; ++i) {
    ASSERT_TRUE(store_->SaveFrame(kId, MakeEntry(i), "s" + std::to_string(i)).ok());
  }
  store_.reset();
  const std::string trajectory = dir_ + "/" + kId + "/trajectory.pb";
  // Frame 3 appended but its state never written, then half of frame 4.
  AppendToFile(trajectory, EncodeTrajectoryEntry(MakeEntry(3)));
  const std::string next = EncodeTrajectoryEntry(MakeEntry(4));
  AppendToFile(trajectory, next.substr(0, next.size() / 2));

  auto reopened = CheckpointStore::Open(dir_, absl::Seconds(1));
  ASSERT_TRUE(reopened.ok());
  auto sessions = (*reopened)->LoadAll();
  ASSERT_EQ(sessions.size(), 1u);
  ASSERT_TRUE(sessions[0].ok()) << sessions[0].status();
  EXPECT_EQ(sessions[0]->engine_state, "s2");
  ASSERT_EQ(sessions[0]->trajectory.size(), 3u);
  EXPECT_EQ(sessions[0]->trajectory.back().frame_index, 2u);
  // The torn tail is cut off, so the next frame appends cleanly.
  ASSERT_TRUE((*reopened)->SaveFrame(kId, MakeEntry(3), "s3").ok());
  auto again = (*reopened)->LoadAll();
  ASSERT_TRUE(again[0].ok()) << again[0].status();
  EXPECT_EQ(again[0]->trajectory.size(), 4u);
}

TEST_F(CheckpointStoreTest, RemovedSessionsAreGoneAndForeignOrBrokenFoldersAreReported) {
  ASSERT_TRUE(store_->AddSession(kId, "alice", MakeRequest()).ok());
  ASSERT_TRUE(store_->AddSession(kOtherId, "bob", MakeRequest()).ok());
  ASSERT_TRUE(store_->SaveFrame(kId, MakeEntry(0), "s0").ok());
  store_->RemoveSession(kId);
  struct stat st;
  EXPECT_NE(::stat((dir_ + "/" + kId).c_str(), &st), 0);
  // Not a session id: ignored, never read.
  ASSERT_EQ(::mkdir((dir_ + "/lost+found").c_str(), 0700), 0);
  // bob's session file damaged.
  {
    std::ofstream out(dir_ + "/" + kOtherId + "/session.pb", std::ios::binary | std::ios::trunc);
    out << "garbage";
  }
  auto sessions = store_->LoadAll();
  ASSERT_EQ(sessions.size(), 1u);
  EXPECT_EQ(sessions[0].status().code(), absl::StatusCode::kDataLoss);
  EXPECT_NE(sessions[0].status().message().find(kOtherId), std::string::npos);

  EXPECT_EQ(store_->AddSession("../etc", "eve", MakeRequest()).code(),
            absl::StatusCode::kInvalidArgument);
}

TEST_F(CheckpointStoreTest, AcceptsReplicaTaggedIdsAndNothingPathLike) {
  // vo_server --advertise_address ids: "<8 hex tag>-<32 hex>".
  const std::string tagged = std::string("0a1b2c3d-") + kId;
  ASSERT_TRUE(store_->AddSession(tagged, "alice", MakeRequest()).ok());
  ASSERT_TRUE(store_->SaveFrame(tagged, MakeEntry(0), "s0").ok());
  for (const std::string& bad :
       {std::string("../etc"), std::string("0a1b2c3d/x"), std::string("0a1b.2c3d"),
        std::string("-0a1b2c3d"), std::string("0A1B2C3D-") + kId, std::string("0a1b 2c3d"),
        std::string(65, 'a'), std::string()}) {
    SCOPED_TRACE(bad);
    EXPECT_EQ(store_->AddSession(bad, "eve", MakeRequest()).code(),
              absl::StatusCode::kInvalidArgument);
  }
  store_.reset();
  auto reopened = CheckpointStore::Open(dir_, absl::Seconds(1));
  ASSERT_TRUE(reopened.ok());
  auto sessions = (*reopened)->LoadAll();
  ASSERT_EQ(sessions.size(), 1u);
  ASSERT_TRUE(sessions[0].ok()) << sessions[0].status();
  EXPECT_EQ(sessions[0]->id, tagged);
  EXPECT_EQ(sessions[0]->trajectory.size(), 1u);
}

TEST(CheckpointStore, OpenRefusesAFileOrAnUnwritablePath) {
  const std::string dir = vo::testing::MakeTempDir("checkpoint");
  const std::string file = dir + "/plain-file";
  std::ofstream(file) << "x";
  EXPECT_FALSE(CheckpointStore::Open(file, absl::Seconds(1)).ok());
  EXPECT_FALSE(CheckpointStore::Open("", absl::Seconds(1)).ok());
  EXPECT_FALSE(CheckpointStore::Open(file + "/sub", absl::Seconds(1)).ok());
}

}  // namespace
}  // namespace vo::server
