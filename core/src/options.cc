#include "vo/core/options.h"

#include <cmath>

#include "absl/strings/str_cat.h"
#include "vo/core/stereo_odometry.h"

namespace vo {
namespace {

absl::Status Bad(absl::string_view field, absl::string_view expectation, double value) {
  return absl::InvalidArgumentError(absl::StrCat(field, " is ", value, ", expected ", expectation));
}

// Checks lo <= value <= hi and that value is finite.
absl::Status CheckRange(absl::string_view field, double value, double lo, double hi) {
  if (!std::isfinite(value) || value < lo || value > hi) {
    return Bad(field, absl::StrCat("a value in [", lo, ", ", hi, "]"), value);
  }
  return absl::OkStatus();
}

template <typename Enum, size_t N>
absl::StatusOr<Enum> ParseEnum(absl::string_view kind, absl::string_view name,
                               const std::pair<absl::string_view, Enum> (&table)[N]) {
  std::string choices;
  for (const auto& [text, value] : table) {
    if (text == name) return value;
    absl::StrAppend(&choices, choices.empty() ? "" : ", ", text);
  }
  return absl::InvalidArgumentError(
      absl::StrCat("unknown ", kind, " '", name, "' (choose one of: ", choices, ")"));
}

template <typename Enum, size_t N>
absl::string_view EnumName(Enum v, const std::pair<absl::string_view, Enum> (&table)[N]) {
  for (const auto& [text, value] : table) {
    if (value == v) return text;
  }
  return "unknown";
}

constexpr std::pair<absl::string_view, DetectorType> kDetectors[] = {{"fast", DetectorType::kFast},
                                                                     {"gftt", DetectorType::kGftt},
                                                                     {"orb", DetectorType::kOrb},
                                                                     {"sift", DetectorType::kSift}};
constexpr std::pair<absl::string_view, DepthSource> kDepthSources[] = {
    {"sparse", DepthSource::kSparse},
    {"bm", DepthSource::kStereoBm},
    {"sgbm", DepthSource::kStereoSgbm}};
constexpr std::pair<absl::string_view, TemporalMatcher> kMatchers[] = {
    {"klt", TemporalMatcher::kKlt}, {"descriptor", TemporalMatcher::kDescriptor}};

#define VO_RETURN_IF_ERROR(expr)                       \
  do {                                                 \
    if (absl::Status s_ = (expr); !s_.ok()) return s_; \
  } while (0)

}  // namespace

absl::string_view ToString(DetectorType v) { return EnumName(v, kDetectors); }
absl::string_view ToString(DepthSource v) { return EnumName(v, kDepthSources); }
absl::string_view ToString(TemporalMatcher v) { return EnumName(v, kMatchers); }
absl::StatusOr<DetectorType> ParseDetectorType(absl::string_view name) {
  return ParseEnum("detector", name, kDetectors);
}
absl::StatusOr<DepthSource> ParseDepthSource(absl::string_view name) {
  return ParseEnum("depth source", name, kDepthSources);
}
absl::StatusOr<TemporalMatcher> ParseTemporalMatcher(absl::string_view name) {
  return ParseEnum("temporal matcher", name, kMatchers);
}

absl::string_view ToString(TrackingState state) {
  switch (state) {
    case TrackingState::kInitializing:
      return "initializing";
    case TrackingState::kTracking:
      return "tracking";
    case TrackingState::kLost:
      return "lost";
  }
  return "unknown";
}

absl::Status FeatureOptions::Validate() const {
  VO_RETURN_IF_ERROR(CheckRange("features.bucket_width_px", bucket_width_px, 8, 4096));
  VO_RETURN_IF_ERROR(CheckRange("features.bucket_height_px", bucket_height_px, 8, 4096));
  VO_RETURN_IF_ERROR(
      CheckRange("features.max_features_per_bucket", max_features_per_bucket, 1, 1000));
  VO_RETURN_IF_ERROR(CheckRange("features.fast_threshold", fast_threshold, 1, 255));
  VO_RETURN_IF_ERROR(CheckRange("features.min_distance_px", min_distance_px, 0, 256));
  VO_RETURN_IF_ERROR(CheckRange("features.border_px", border_px, 4, 256));
  return absl::OkStatus();
}

absl::Status StereoMatchOptions::Validate() const {
  VO_RETURN_IF_ERROR(CheckRange("stereo.patch_radius_px", patch_radius_px, 1, 15));
  VO_RETURN_IF_ERROR(CheckRange("stereo.min_disparity_px", min_disparity_px, 0, 1024));
  VO_RETURN_IF_ERROR(
      CheckRange("stereo.max_disparity_px", max_disparity_px, min_disparity_px + 1, 2048));
  VO_RETURN_IF_ERROR(CheckRange("stereo.max_mean_abs_diff", max_mean_abs_diff, 0.1, 255));
  VO_RETURN_IF_ERROR(CheckRange("stereo.uniqueness_ratio", uniqueness_ratio, 0.1, 1.0));
  VO_RETURN_IF_ERROR(CheckRange("stereo.max_lr_error_px", max_lr_error_px, 0.0, 16));
  return absl::OkStatus();
}

absl::Status DenseStereoOptions::Validate() const {
  VO_RETURN_IF_ERROR(CheckRange("dense.num_disparities", num_disparities, 16, 1024));
  if (num_disparities % 16 != 0) {
    return Bad("dense.num_disparities", "a multiple of 16", num_disparities);
  }
  VO_RETURN_IF_ERROR(CheckRange("dense.block_size", block_size, 3, 51));
  if (block_size % 2 == 0) return Bad("dense.block_size", "an odd number", block_size);
  return absl::OkStatus();
}

absl::Status TemporalOptions::Validate() const {
  VO_RETURN_IF_ERROR(CheckRange("temporal.klt_window_px", klt_window_px, 5, 61));
  if (klt_window_px % 2 == 0) {
    return Bad("temporal.klt_window_px", "an odd number", klt_window_px);
  }
  VO_RETURN_IF_ERROR(CheckRange("temporal.klt_pyramid_levels", klt_pyramid_levels, 0, 8));
  VO_RETURN_IF_ERROR(CheckRange("temporal.klt_max_iterations", klt_max_iterations, 1, 100));
  VO_RETURN_IF_ERROR(CheckRange("temporal.max_circular_error_px", max_circular_error_px, 0.05, 16));
  VO_RETURN_IF_ERROR(CheckRange("temporal.max_row_error_px", max_row_error_px, 0.05, 16));
  VO_RETURN_IF_ERROR(CheckRange("temporal.ratio", ratio, 0.1, 1.0));
  VO_RETURN_IF_ERROR(CheckRange("temporal.road_below_camera_m", road_below_camera_m, 0.0, 100.0));
  return absl::OkStatus();
}

absl::Status RansacOptions::Validate() const {
  VO_RETURN_IF_ERROR(CheckRange("ransac.max_iterations", max_iterations, 1, 100000));
  VO_RETURN_IF_ERROR(CheckRange("ransac.inlier_threshold_px", inlier_threshold_px, 0.05, 100));
  VO_RETURN_IF_ERROR(CheckRange("ransac.confidence", confidence, 0.5, 0.999999999));
  return absl::OkStatus();
}

absl::Status RefinementOptions::Validate() const {
  VO_RETURN_IF_ERROR(CheckRange("refinement.max_iterations", max_iterations, 1, 1000));
  VO_RETURN_IF_ERROR(CheckRange("refinement.huber_px", huber_px, 0.01, 100));
  VO_RETURN_IF_ERROR(
      CheckRange("refinement.final_inlier_threshold_px", final_inlier_threshold_px, 0.05, 100));
  return absl::OkStatus();
}

absl::Status KeyframeOptions::Validate() const {
  VO_RETURN_IF_ERROR(CheckRange("keyframe.min_translation_m", min_translation_m, 0, 10));
  VO_RETURN_IF_ERROR(CheckRange("keyframe.min_rotation_deg", min_rotation_deg, 0, 45));
  return absl::OkStatus();
}

absl::Status SelfCalibrationOptions::Validate() const {
  VO_RETURN_IF_ERROR(
      CheckRange("self_calibration.max_disparity_offset_px", max_disparity_offset_px, 0, 10));
  VO_RETURN_IF_ERROR(CheckRange("self_calibration.initial_disparity_offset_px",
                                initial_disparity_offset_px, -max_disparity_offset_px,
                                max_disparity_offset_px));
  VO_RETURN_IF_ERROR(
      CheckRange("self_calibration.prior_information", prior_information, 1e-3, 1e12));
  return absl::OkStatus();
}

absl::Status StereoOdometryOptions::Validate() const {
  VO_RETURN_IF_ERROR(features.Validate());
  VO_RETURN_IF_ERROR(stereo.Validate());
  VO_RETURN_IF_ERROR(dense.Validate());
  VO_RETURN_IF_ERROR(temporal.Validate());
  VO_RETURN_IF_ERROR(ransac.Validate());
  VO_RETURN_IF_ERROR(refinement.Validate());
  VO_RETURN_IF_ERROR(keyframe.Validate());
  VO_RETURN_IF_ERROR(self_calibration.Validate());
  VO_RETURN_IF_ERROR(CheckRange("min_inliers", min_inliers, 4, 100000));
  VO_RETURN_IF_ERROR(CheckRange("max_depth_baselines", max_depth_baselines, 1, 100000));
  VO_RETURN_IF_ERROR(CheckRange("max_acceleration_mps2", max_acceleration_mps2, 0, 1e6));
  VO_RETURN_IF_ERROR(CheckRange("num_threads", num_threads, 1, 64));
  if (temporal.matcher == TemporalMatcher::kDescriptor &&
      !(features.detector == DetectorType::kOrb || features.detector == DetectorType::kSift)) {
    return absl::InvalidArgumentError(
        absl::StrCat("temporal.matcher 'descriptor' needs features.detector 'orb' or 'sift', got '",
                     ToString(features.detector), "'"));
  }
  // OpenCV's StereoBM refuses windows below 5 pixels (SGBM takes 3); without
  // this every frame would fail inside OpenCV (found by
  // tests/fuzz/fuzz_session_config).
  if (depth == DepthSource::kStereoBm && dense.block_size < 5) {
    return Bad("dense.block_size", "at least 5 with depth 'stereo_bm'", dense.block_size);
  }
  return absl::OkStatus();
}

}  // namespace vo
