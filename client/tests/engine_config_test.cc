#include "vo/client/engine_config.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <fstream>
#include <string>
#include <utility>
#include <vector>

#include "test_support.h"

namespace vo::client {
namespace {

using ::testing::HasSubstr;

// Every field set to a value that differs from its default.
constexpr char kAllFields[] = R"(%YAML:1.0
features:
  detector: orb
  bucket_width_px: 80
  bucket_height_px: 40
  max_features_per_bucket: 9
  fast_threshold: 21
  min_distance_px: 5
  border_px: 14
depth: sgbm
stereo:
  patch_radius_px: 3
  min_disparity_px: 2
  max_disparity_px: 160
  max_mean_abs_diff: 12.5
  uniqueness_ratio: 0.8
  max_lr_error_px: 0.75
dense: {num_disparities: 96, block_size: 9}
temporal:
  matcher: descriptor
  klt_window_px: 21
  klt_pyramid_levels: 4
  klt_max_iterations: 30
  max_circular_error_px: 1.25
  max_row_error_px: 1.5
  ratio: 0.7
  warped_templates: false
  road_below_camera_m: 1.1
ransac: {max_iterations: 300, inlier_threshold_px: 2, confidence: 0.99, seed: 7}
refinement: {max_iterations: 10, huber_px: 1.5, final_inlier_threshold_px: 2.5}
keyframe: {min_translation_m: 0.05, min_rotation_deg: 0.2}
self_calibration:
  estimate_disparity_offset: false
  initial_disparity_offset_px: -0.25
  prior_information: 40
  max_disparity_offset_px: 0.75
  estimate_radial_distortion: false
min_inliers: 20
max_depth_baselines: 80.5
max_acceleration_mps2: 40
num_threads: 1
)";

TEST(ParseEngineOptionsYaml, ReadsEveryField) {
  absl::StatusOr<StereoOdometryOptions> parsed = ParseEngineOptionsYaml(kAllFields);
  ASSERT_TRUE(parsed.ok()) << parsed.status();
  const StereoOdometryOptions& o = *parsed;
  EXPECT_EQ(o.features.detector, DetectorType::kOrb);
  EXPECT_EQ(o.features.bucket_width_px, 80);
  EXPECT_EQ(o.features.bucket_height_px, 40);
  EXPECT_EQ(o.features.max_features_per_bucket, 9);
  EXPECT_EQ(o.features.fast_threshold, 21);
  EXPECT_EQ(o.features.min_distance_px, 5);
  EXPECT_EQ(o.features.border_px, 14);
  EXPECT_EQ(o.depth, DepthSource::kStereoSgbm);
  EXPECT_EQ(o.stereo.patch_radius_px, 3);
  EXPECT_EQ(o.stereo.min_disparity_px, 2);
  EXPECT_EQ(o.stereo.max_disparity_px, 160);
  EXPECT_EQ(o.stereo.max_mean_abs_diff, 12.5);
  EXPECT_EQ(o.stereo.uniqueness_ratio, 0.8);
  EXPECT_EQ(o.stereo.max_lr_error_px, 0.75);
  EXPECT_EQ(o.dense.num_disparities, 96);
  EXPECT_EQ(o.dense.block_size, 9);
  EXPECT_EQ(o.temporal.matcher, TemporalMatcher::kDescriptor);
  EXPECT_EQ(o.temporal.klt_window_px, 21);
  EXPECT_EQ(o.temporal.klt_pyramid_levels, 4);
  EXPECT_EQ(o.temporal.klt_max_iterations, 30);
  EXPECT_EQ(o.temporal.max_circular_error_px, 1.25);
  EXPECT_EQ(o.temporal.max_row_error_px, 1.5);
  EXPECT_EQ(o.temporal.ratio, 0.7);
  EXPECT_FALSE(o.temporal.warped_templates);
  EXPECT_EQ(o.temporal.road_below_camera_m, 1.1);
  EXPECT_EQ(o.ransac.max_iterations, 300);
  EXPECT_EQ(o.ransac.inlier_threshold_px,
            2.0);  // an integer is accepted for a real.
  EXPECT_EQ(o.ransac.confidence, 0.99);
  EXPECT_EQ(o.ransac.seed, 7u);
  EXPECT_EQ(o.refinement.max_iterations, 10);
  EXPECT_EQ(o.refinement.huber_px, 1.5);
  EXPECT_EQ(o.refinement.final_inlier_threshold_px, 2.5);
  EXPECT_EQ(o.keyframe.min_translation_m, 0.05);
  EXPECT_EQ(o.keyframe.min_rotation_deg, 0.2);
  EXPECT_FALSE(o.self_calibration.estimate_disparity_offset);
  EXPECT_EQ(o.self_calibration.initial_disparity_offset_px, -0.25);
  EXPECT_EQ(o.self_calibration.prior_information, 40.0);
  EXPECT_EQ(o.self_calibration.max_disparity_offset_px, 0.75);
  EXPECT_FALSE(o.self_calibration.estimate_radial_distortion);
  EXPECT_EQ(o.min_inliers, 20);
  EXPECT_EQ(o.max_depth_baselines, 80.5);
  EXPECT_EQ(o.max_acceleration_mps2, 40.0);
  EXPECT_EQ(o.num_threads, 1);
}

TEST(ParseEngineOptionsYaml, MissingKeysKeepDefaultsAndHeaderIsOptional) {
  absl::StatusOr<StereoOdometryOptions> parsed = ParseEngineOptionsYaml(
      "features: {detector: gftt, max_features_per_bucket: 4}\n"
      "depth: bm\nnum_threads: 2\n");
  ASSERT_TRUE(parsed.ok()) << parsed.status();
  const StereoOdometryOptions defaults;
  EXPECT_EQ(parsed->features.detector, DetectorType::kGftt);
  EXPECT_EQ(parsed->features.max_features_per_bucket, 4);
  EXPECT_EQ(parsed->features.bucket_width_px, defaults.features.bucket_width_px);
  EXPECT_EQ(parsed->depth, DepthSource::kStereoBm);
  EXPECT_EQ(parsed->num_threads, 2);
  EXPECT_EQ(parsed->ransac.seed, defaults.ransac.seed);
}

TEST(ParseEngineOptionsYaml, EmptyTextGivesDefaults) {
  absl::StatusOr<StereoOdometryOptions> parsed = ParseEngineOptionsYaml("");
  ASSERT_TRUE(parsed.ok()) << parsed.status();
  EXPECT_EQ(FormatEngineOptionsYaml(*parsed), FormatEngineOptionsYaml({}));
}

TEST(ParseEngineOptionsYaml, UnknownKeyIsInvalidArgumentNamingIt) {
  absl::StatusOr<StereoOdometryOptions> nested =
      ParseEngineOptionsYaml("features: {detektor: fast}\n", "opts.yaml");
  ASSERT_FALSE(nested.ok());
  EXPECT_EQ(nested.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(nested.status().message(), HasSubstr("opts.yaml"));
  EXPECT_THAT(nested.status().message(), HasSubstr("'features.detektor'"));

  absl::StatusOr<StereoOdometryOptions> top = ParseEngineOptionsYaml("threads: 2\n");
  ASSERT_FALSE(top.ok());
  EXPECT_EQ(top.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(top.status().message(), HasSubstr("unknown key 'threads'"));
}

TEST(ParseEngineOptionsYaml, BadEnumValueNamesKeyAndValue) {
  absl::StatusOr<StereoOdometryOptions> parsed = ParseEngineOptionsYaml("depth: stereo\n");
  ASSERT_FALSE(parsed.ok());
  EXPECT_EQ(parsed.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(parsed.status().message(), HasSubstr("depth"));
  EXPECT_THAT(parsed.status().message(), HasSubstr("'stereo'"));

  absl::StatusOr<StereoOdometryOptions> matcher =
      ParseEngineOptionsYaml("temporal: {matcher: flow}\n");
  ASSERT_FALSE(matcher.ok());
  EXPECT_THAT(matcher.status().message(), HasSubstr("temporal.matcher"));
}

TEST(ParseEngineOptionsYaml, WrongTypesAreInvalidArgument) {
  for (const char* text :
       {"num_threads: two\n", "num_threads: 2.5\n", "features: fast\n", "depth: 3\n",
        "ransac: {seed: -1}\n", "stereo: {uniqueness_ratio: high}\n",
        "self_calibration: {estimate_disparity_offset: yes}\n",
        "self_calibration: {estimate_disparity_offset: 2}\n"}) {
    absl::StatusOr<StereoOdometryOptions> parsed = ParseEngineOptionsYaml(text);
    ASSERT_FALSE(parsed.ok()) << text;
    EXPECT_EQ(parsed.status().code(), absl::StatusCode::kInvalidArgument) << text;
  }
  absl::StatusOr<StereoOdometryOptions> parsed = ParseEngineOptionsYaml("num_threads: two\n");
  EXPECT_THAT(parsed.status().message(), HasSubstr("num_threads: expected an integer"));
}

TEST(ParseEngineOptionsYaml, BooleansAreTrueFalseZeroOrOne) {
  for (const auto& [text, expected] : std::vector<std::pair<const char*, bool>>{
           {"self_calibration: {estimate_disparity_offset: false}\n", false},
           {"self_calibration: {estimate_disparity_offset: true}\n", true},
           {"self_calibration: {estimate_disparity_offset: 0}\n", false},
           {"self_calibration: {estimate_disparity_offset: 1}\n", true}}) {
    absl::StatusOr<StereoOdometryOptions> parsed = ParseEngineOptionsYaml(text);
    ASSERT_TRUE(parsed.ok()) << text << parsed.status();
    EXPECT_EQ(parsed->self_calibration.estimate_disparity_offset, expected) << text;
  }
  absl::StatusOr<StereoOdometryOptions> parsed =
      ParseEngineOptionsYaml("self_calibration: {estimate_disparity_offset: yes}\n");
  EXPECT_THAT(
      parsed.status().message(),
      HasSubstr("self_calibration.estimate_disparity_offset: expected true, false, 0 or 1"));
}

TEST(ParseEngineOptionsYaml, RepeatedKeyIsInvalidArgument) {
  absl::StatusOr<StereoOdometryOptions> parsed =
      ParseEngineOptionsYaml("num_threads: 1\nnum_threads: 2\n");
  ASSERT_FALSE(parsed.ok());
  EXPECT_THAT(parsed.status().message(), HasSubstr("'num_threads' appears twice"));
}

TEST(ParseEngineOptionsYaml, SyntaxErrorIsInvalidArgument) {
  absl::StatusOr<StereoOdometryOptions> parsed =
      ParseEngineOptionsYaml("features: {detector: fast\n", "broken.yaml");
  ASSERT_FALSE(parsed.ok());
  EXPECT_EQ(parsed.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(parsed.status().message(), HasSubstr("broken.yaml"));
}

TEST(ParseEngineOptionsYaml, ValuesMustPassValidate) {
  absl::StatusOr<StereoOdometryOptions> parsed =
      ParseEngineOptionsYaml("dense: {num_disparities: 100}\n");
  ASSERT_FALSE(parsed.ok());
  EXPECT_EQ(parsed.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(parsed.status().message(), HasSubstr("dense.num_disparities"));
}

TEST(ParseEngineOptionsYaml, SeedAboveInt32AsQuotedString) {
  absl::StatusOr<StereoOdometryOptions> parsed =
      ParseEngineOptionsYaml("ransac: {seed: \"12345678901\"}\n");
  ASSERT_TRUE(parsed.ok()) << parsed.status();
  EXPECT_EQ(parsed->ransac.seed, 12345678901u);
}

TEST(FormatEngineOptionsYaml, RoundTripsEveryField) {
  absl::StatusOr<StereoOdometryOptions> parsed = ParseEngineOptionsYaml(kAllFields);
  ASSERT_TRUE(parsed.ok()) << parsed.status();
  parsed->ransac.seed = 12345678901u;  // also the quoted form.
  const std::string text = FormatEngineOptionsYaml(*parsed);
  absl::StatusOr<StereoOdometryOptions> again = ParseEngineOptionsYaml(text);
  ASSERT_TRUE(again.ok()) << again.status() << "\n" << text;
  EXPECT_EQ(FormatEngineOptionsYaml(*again), text);
  EXPECT_EQ(again->ransac.seed, 12345678901u);
  EXPECT_EQ(again->stereo.max_lr_error_px, 0.75);
  EXPECT_THAT(text, HasSubstr("features:\n  detector: orb\n"));
  EXPECT_THAT(text, HasSubstr("\ndepth: sgbm\n"));
}

TEST(FormatEngineOptionsYaml, DefaultsRoundTrip) {
  const StereoOdometryOptions defaults;
  const std::string text = FormatEngineOptionsYaml(defaults);
  absl::StatusOr<StereoOdometryOptions> parsed = ParseEngineOptionsYaml(text);
  ASSERT_TRUE(parsed.ok()) << parsed.status();
  EXPECT_EQ(FormatEngineOptionsYaml(*parsed), text);
}

TEST(LoadEngineOptionsYaml, ReadsFileAndReportsMissingFile) {
  const std::string dir = vo::testing::MakeTempDir("engine_config");
  const std::string path = dir + "/options.yaml";
  std::ofstream(path) << "depth: sgbm\nnum_threads: 1\n";
  absl::StatusOr<StereoOdometryOptions> loaded = LoadEngineOptionsYaml(path);
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  EXPECT_EQ(loaded->depth, DepthSource::kStereoSgbm);

  absl::StatusOr<StereoOdometryOptions> missing = LoadEngineOptionsYaml(dir + "/none.yaml");
  ASSERT_FALSE(missing.ok());
  EXPECT_EQ(missing.status().code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(missing.status().message(), HasSubstr("none.yaml"));
}

TEST(ApplyEngineOptionOverrides, SetFieldsWinOthersKept) {
  StereoOdometryOptions options;
  options.depth = DepthSource::kStereoBm;
  options.num_threads = 2;
  EngineOptionOverrides overrides;
  overrides.detector = DetectorType::kOrb;
  overrides.temporal = TemporalMatcher::kDescriptor;
  overrides.max_features_per_bucket = 3;
  ApplyEngineOptionOverrides(overrides, &options);
  EXPECT_EQ(options.features.detector, DetectorType::kOrb);
  EXPECT_EQ(options.temporal.matcher, TemporalMatcher::kDescriptor);
  EXPECT_EQ(options.features.max_features_per_bucket, 3);
  EXPECT_EQ(options.depth, DepthSource::kStereoBm);
  EXPECT_EQ(options.num_threads, 2);
}

}  // namespace
}  // namespace vo::client
