// Checkpoints written in the binary format of older servers (before the
// protobuf records): a folder written by that server
// (server/tests/data/legacy_checkpoint: an 80x60 rig, four frames, the
// engine's real state) loads with the same session state and is rewritten
// in the current format; records of still older versions read with the
// missing estimates at zero.

#include "legacy_checkpoint_format.h"

#include <gtest/gtest.h>
#include <sys/stat.h>

#include <cstdlib>
#include <cstring>
#include <string>

#include "absl/time/time.h"
#include "checkpoint_store.h"
#include "checkpoint_test_support.h"
#include "test_support.h"
#include "vo/core/stereo_odometry.h"
#include "vo/wire/core_conversion.h"

namespace vo::server {
namespace {

using testing::ExpectSameEntry;

const char kFixtureId[] = "0123456789abcdef0123456789abcdef";

// The entries the fixture's server stored: frame 10 + i, with these values.
TrajectoryEntry FixtureEntry(int i) {
  TrajectoryEntry e;
  e.frame_index = 10 + i;
  TrackResult& r = e.result;
  r.timestamp_ns = 100000000LL * i + 5;
  r.state = i == 0 ? TrackingState::kInitializing : TrackingState::kLost;
  r.prev_from_curr.rotation = Eigen::Quaterniond(1.0, 1e-3 * i, -2e-3, 3e-4 * i);
  r.prev_from_curr.translation = Eigen::Vector3d(0.01 * i, -0.02, 0.9 + 1e-9 * i);
  r.world_from_cam.rotation = Eigen::Quaterniond(0.9999, 0.01, -0.005 * i, 0.002);
  r.world_from_cam.translation = Eigen::Vector3d(0.1, 0.05 * i, 0.9 * i);
  r.num_features = 6;
  r.num_inliers = 3 + i;
  r.reprojection_rmse_px = 0.3125 + i;
  r.is_keyframe = true;
  r.message = i == 0 ? "frame 0"
                     : "only 0 temporal matches (need 12); the reference frame has only 0 "
                       "features, so no other prediction was tried";
  r.disparity_offset_px = 0.125 * i;
  r.radial_k1 = -0.001 * i;
  r.timings = {1.5 + i, 2.25, 3.125, 4.0625, 5.5, 17.75};
  e.timings = {0.5 + i, 1.25, 20.5};
  return e;
}

bool Exists(const std::string& path) {
  struct stat st;
  return ::stat(path.c_str(), &st) == 0;
}

// A copy of the fixture folder: loading rewrites it.
std::string CopyOfFixture() {
  const std::string dir = vo::testing::MakeTempDir("legacy_checkpoint") + "/store";
  const std::string command = "cp -r '" + std::string(VO_SOURCE_DIR) +
                              "/server/tests/data/legacy_checkpoint' '" + dir + "'";
  EXPECT_EQ(std::system(command.c_str()), 0) << command;
  return dir;
}

void ExpectFixtureSession(const CheckpointStore::StoredSession& s) {
  EXPECT_EQ(s.id, kFixtureId);
  EXPECT_EQ(s.principal, "alice");
  EXPECT_EQ(s.request.label(), "legacy-fixture");
  ASSERT_EQ(s.trajectory.size(), 4u);
  for (int i = 0; i < 4; ++i) {
    SCOPED_TRACE(i);
    ExpectSameEntry(s.trajectory[i], FixtureEntry(i));
  }
  // The engine's bytes after frame 13, exactly.
  EXPECT_EQ(s.engine_state.size(), 10022u);
  EXPECT_EQ(RecordChecksum(s.engine_state), 0x647c19c54fc4721aull);
}

TEST(LegacyCheckpoint, FolderOfAnOlderServerLoadsWithTheSameStateAndIsRewritten) {
  const std::string dir = CopyOfFixture();
  auto store = CheckpointStore::Open(dir, absl::Seconds(1));
  ASSERT_TRUE(store.ok()) << store.status();
  auto sessions = (*store)->LoadAll();
  ASSERT_EQ(sessions.size(), 1u);
  ASSERT_TRUE(sessions[0].ok()) << sessions[0].status();
  ExpectFixtureSession(*sessions[0]);

  // The engine continues from the stored state.
  absl::StatusOr<StereoRig> rig =
      wire::RigFromProto(sessions[0]->request.calibration().rectified());
  ASSERT_TRUE(rig.ok()) << rig.status();
  StereoOdometryOptions options;
  options.num_threads = 1;
  absl::StatusOr<std::unique_ptr<StereoOdometry>> engine = StereoOdometry::Create(*rig, options);
  ASSERT_TRUE(engine.ok()) << engine.status();
  EXPECT_TRUE((*engine)->RestoreState(sessions[0]->engine_state).ok());

  const std::string session_dir = dir + "/" + kFixtureId;
  for (const char* name : {"session.bin", "trajectory.bin", "state.bin"}) {
    EXPECT_FALSE(Exists(session_dir + "/" + name)) << name;
  }
  for (const char* name : {"session.pb", "trajectory.pb", "state.pb"}) {
    EXPECT_TRUE(Exists(session_dir + "/" + name)) << name;
  }
  // It goes on in the current format, and loads the same again.
  TrajectoryEntry next = FixtureEntry(4);
  ASSERT_TRUE((*store)->SaveFrame(kFixtureId, next, sessions[0]->engine_state).ok());
  store->reset();
  auto reopened = CheckpointStore::Open(dir, absl::Seconds(1));
  ASSERT_TRUE(reopened.ok());
  auto again = (*reopened)->LoadAll();
  ASSERT_EQ(again.size(), 1u);
  ASSERT_TRUE(again[0].ok()) << again[0].status();
  ASSERT_EQ(again[0]->trajectory.size(), 5u);
  ExpectSameEntry(again[0]->trajectory[4], next);
  again[0]->trajectory.pop_back();
  ExpectFixtureSession(*again[0]);
}

// Rewraps a record's payload cut to `payload_size` bytes as the writer of an
// older version would have framed it: magic, size, payload, FNV-1a checksum.
std::string OlderRecord(const std::string& record, size_t payload_size) {
  const std::string payload = record.substr(8, payload_size);
  const uint64_t checksum = RecordChecksum(payload);
  const uint32_t size = static_cast<uint32_t>(payload.size());
  std::string older = record.substr(0, 4);
  older.append(reinterpret_cast<const char*>(&size), sizeof(size));
  older.append(payload);
  older.append(reinterpret_cast<const char*>(&checksum), sizeof(checksum));
  return older;
}

TEST(LegacyCheckpoint, RecordsOfOlderVersionsLoadWithTheMissingEstimatesAtZero) {
  const TrajectoryEntry e = FixtureEntry(2);
  const std::string record = legacy_checkpoint::EncodeTrajectoryEntry(e);
  uint32_t payload_size = 0;
  std::memcpy(&payload_size, record.data() + 4, sizeof(payload_size));
  ASSERT_EQ(record.size(), 4 + 4 + payload_size + 8u);
  absl::string_view whole = record;
  TrajectoryEntry decoded;
  ASSERT_TRUE(legacy_checkpoint::DecodeTrajectoryEntry(&whole, &decoded));
  ExpectSameEntry(decoded, e);

  struct Older {
    size_t cut;  // bytes missing at the end of the payload
    double offset, k1;
  };
  // Before the radial estimate (no k1), and before the self-calibration (no
  // offset either).
  for (const Older& older : {Older{8, 0.25, 0.0}, Older{16, 0.0, 0.0}}) {
    SCOPED_TRACE(older.cut);
    const std::string bytes = OlderRecord(record, payload_size - older.cut);
    absl::string_view view = bytes;
    ASSERT_TRUE(legacy_checkpoint::DecodeTrajectoryEntry(&view, &decoded));
    EXPECT_TRUE(view.empty());
    EXPECT_EQ(decoded.result.disparity_offset_px, older.offset);
    EXPECT_EQ(decoded.result.radial_k1, older.k1);
    EXPECT_EQ(decoded.result.num_features, e.result.num_features);
    EXPECT_EQ(decoded.timings.total_ms, e.timings.total_ms);
  }
  // A payload cut inside the offset is damage, not an older version.
  const std::string torn = OlderRecord(record, payload_size - 12);
  absl::string_view view = torn;
  EXPECT_FALSE(legacy_checkpoint::DecodeTrajectoryEntry(&view, &decoded));
}

}  // namespace
}  // namespace vo::server
