#ifndef VO_SERVER_TESTS_CHECKPOINT_TEST_SUPPORT_H_
#define VO_SERVER_TESTS_CHECKPOINT_TEST_SUPPORT_H_

#include <gtest/gtest.h>

#include "types.h"

namespace vo::server::testing {

// Every field equal, bit for bit: what a checkpoint must give back.
inline void ExpectSameEntry(const TrajectoryEntry& a, const TrajectoryEntry& b) {
  EXPECT_EQ(a.frame_index, b.frame_index);
  const TrackResult& x = a.result;
  const TrackResult& y = b.result;
  EXPECT_EQ(x.timestamp_ns, y.timestamp_ns);
  EXPECT_EQ(x.state, y.state);
  EXPECT_EQ(x.prev_from_curr.rotation.coeffs(), y.prev_from_curr.rotation.coeffs());
  EXPECT_EQ(x.prev_from_curr.translation, y.prev_from_curr.translation);
  EXPECT_EQ(x.world_from_cam.rotation.coeffs(), y.world_from_cam.rotation.coeffs());
  EXPECT_EQ(x.world_from_cam.translation, y.world_from_cam.translation);
  EXPECT_EQ(x.num_features, y.num_features);
  EXPECT_EQ(x.num_stereo_matches, y.num_stereo_matches);
  EXPECT_EQ(x.num_temporal_matches, y.num_temporal_matches);
  EXPECT_EQ(x.num_inliers, y.num_inliers);
  EXPECT_EQ(x.reprojection_rmse_px, y.reprojection_rmse_px);
  EXPECT_EQ(x.is_keyframe, y.is_keyframe);
  EXPECT_EQ(x.message, y.message);
  EXPECT_EQ(x.disparity_offset_px, y.disparity_offset_px);
  EXPECT_EQ(x.radial_k1, y.radial_k1);
  EXPECT_EQ(x.timings.pyramid_ms, y.timings.pyramid_ms);
  EXPECT_EQ(x.timings.detect_ms, y.timings.detect_ms);
  EXPECT_EQ(x.timings.stereo_ms, y.timings.stereo_ms);
  EXPECT_EQ(x.timings.temporal_ms, y.timings.temporal_ms);
  EXPECT_EQ(x.timings.motion_ms, y.timings.motion_ms);
  EXPECT_EQ(x.timings.total_ms, y.timings.total_ms);
  EXPECT_EQ(a.timings.queue_ms, b.timings.queue_ms);
  EXPECT_EQ(a.timings.decode_ms, b.timings.decode_ms);
  EXPECT_EQ(a.timings.total_ms, b.timings.total_ms);
}

}  // namespace vo::server::testing

#endif  // VO_SERVER_TESTS_CHECKPOINT_TEST_SUPPORT_H_
