#include "vo/core/options.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

namespace vo {
namespace {

using ::testing::HasSubstr;

TEST(StereoOdometryOptions, DefaultsAreValid) {
  EXPECT_TRUE(StereoOdometryOptions().Validate().ok());
}

TEST(StereoOdometryOptions, BadFieldIsNamed) {
  struct Case {
    const char* field;
    void (*mutate)(StereoOdometryOptions*);
  };
  const Case cases[] = {
      {"features.bucket_width_px",
       [](StereoOdometryOptions* o) { o->features.bucket_width_px = 0; }},
      {"features.max_features_per_bucket",
       [](StereoOdometryOptions* o) { o->features.max_features_per_bucket = 0; }},
      {"stereo.max_disparity_px", [](StereoOdometryOptions* o) { o->stereo.max_disparity_px = 0; }},
      {"dense.num_disparities", [](StereoOdometryOptions* o) { o->dense.num_disparities = 100; }},
      {"dense.block_size", [](StereoOdometryOptions* o) { o->dense.block_size = 10; }},
      {"temporal.klt_window_px", [](StereoOdometryOptions* o) { o->temporal.klt_window_px = 16; }},
      {"temporal.road_below_camera_m",
       [](StereoOdometryOptions* o) { o->temporal.road_below_camera_m = -0.5; }},
      {"temporal.road_below_camera_m",
       [](StereoOdometryOptions* o) { o->temporal.road_below_camera_m = NAN; }},
      {"ransac.inlier_threshold_px",
       [](StereoOdometryOptions* o) { o->ransac.inlier_threshold_px = NAN; }},
      {"refinement.huber_px", [](StereoOdometryOptions* o) { o->refinement.huber_px = -1; }},
      {"keyframe.min_rotation_deg",
       [](StereoOdometryOptions* o) { o->keyframe.min_rotation_deg = INFINITY; }},
      {"min_inliers", [](StereoOdometryOptions* o) { o->min_inliers = 2; }},
      {"max_acceleration_mps2", [](StereoOdometryOptions* o) { o->max_acceleration_mps2 = NAN; }},
      {"num_threads", [](StereoOdometryOptions* o) { o->num_threads = 0; }},
      {"temporal.matcher",
       [](StereoOdometryOptions* o) {
         o->temporal.matcher = TemporalMatcher::kDescriptor;  // with FAST: no descriptors
       }},
      // Valid for SGBM, refused by OpenCV's StereoBM at every frame (found by
      // tests/fuzz/fuzz_session_config).
      {"dense.block_size",
       [](StereoOdometryOptions* o) {
         o->depth = DepthSource::kStereoBm;
         o->dense.block_size = 3;
       }},
  };
  for (const Case& c : cases) {
    StereoOdometryOptions options;
    c.mutate(&options);
    const absl::Status s = options.Validate();
    EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << c.field;
    EXPECT_THAT(std::string(s.message()), HasSubstr(c.field));
  }
}

TEST(OptionNames, RoundTripAndUnknownNamesListChoices) {
  for (auto d :
       {DetectorType::kFast, DetectorType::kGftt, DetectorType::kOrb, DetectorType::kSift}) {
    EXPECT_EQ(*ParseDetectorType(ToString(d)), d);
  }
  for (auto d : {DepthSource::kSparse, DepthSource::kStereoBm, DepthSource::kStereoSgbm}) {
    EXPECT_EQ(*ParseDepthSource(ToString(d)), d);
  }
  for (auto m : {TemporalMatcher::kKlt, TemporalMatcher::kDescriptor}) {
    EXPECT_EQ(*ParseTemporalMatcher(ToString(m)), m);
  }
  const auto bad = ParseDepthSource("lidar");
  EXPECT_EQ(bad.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(bad.status().message()), HasSubstr("sparse, bm, sgbm"));
}

}  // namespace
}  // namespace vo
