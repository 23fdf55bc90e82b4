#include "vo/wire/core_conversion.h"

#include <cmath>

#include "absl/strings/str_cat.h"

namespace vo::wire {
namespace {

namespace v1 = ::vo::v1;

absl::Status CheckFinite(double value, absl::string_view field) {
  if (!std::isfinite(value)) {
    return absl::InvalidArgumentError(absl::StrCat(field, " is not finite"));
  }
  return absl::OkStatus();
}

absl::StatusOr<cv::Matx33d> Matrix3FromProto(const google::protobuf::RepeatedField<double>& values,
                                             absl::string_view field) {
  if (values.size() != 9) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, " has ", values.size(), " values, expected 9 (3x3 row-major)"));
  }
  cv::Matx33d m;
  for (int i = 0; i < 9; ++i) {
    if (absl::Status s = CheckFinite(values[i], field); !s.ok()) return s;
    m.val[i] = values[i];
  }
  return m;
}

absl::StatusOr<cv::Mat> DistortionFromProto(const google::protobuf::RepeatedField<double>& values,
                                            absl::string_view field) {
  const int n = values.size();
  if (n != 0 && n != 4 && n != 5 && n != 8 && n != 12 && n != 14) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, " has ", n, " values, expected 0, 4, 5, 8, 12 or 14 (OpenCV order)"));
  }
  if (n == 0) return cv::Mat();
  cv::Mat d(1, n, CV_64F);
  for (int i = 0; i < n; ++i) {
    if (absl::Status s = CheckFinite(values[i], field); !s.ok()) return s;
    d.at<double>(0, i) = values[i];
  }
  return d;
}

void Matrix3ToProto(const cv::Matx33d& m, google::protobuf::RepeatedField<double>* out) {
  out->Clear();
  for (int i = 0; i < 9; ++i) out->Add(m.val[i]);
}

void DistortionToProto(const cv::Mat& d, google::protobuf::RepeatedField<double>* out) {
  out->Clear();
  if (d.empty()) return;
  cv::Mat d64;
  d.convertTo(d64, CV_64F);
  d64 = d64.reshape(1, 1);
  for (int i = 0; i < d64.cols; ++i) out->Add(d64.at<double>(0, i));
}

absl::Status DetectorFromProto(v1::Detector proto, DetectorType* out) {
  switch (proto) {
    case v1::DETECTOR_UNSPECIFIED:
      return absl::OkStatus();
    case v1::DETECTOR_FAST:
      *out = DetectorType::kFast;
      return absl::OkStatus();
    case v1::DETECTOR_GFTT:
      *out = DetectorType::kGftt;
      return absl::OkStatus();
    case v1::DETECTOR_ORB:
      *out = DetectorType::kOrb;
      return absl::OkStatus();
    case v1::DETECTOR_SIFT:
      *out = DetectorType::kSift;
      return absl::OkStatus();
    default:
      break;
  }
  return absl::InvalidArgumentError(
      absl::StrCat("options.features.detector has unknown value ", static_cast<int>(proto)));
}

v1::Detector DetectorToProto(DetectorType type) {
  switch (type) {
    case DetectorType::kFast:
      return v1::DETECTOR_FAST;
    case DetectorType::kGftt:
      return v1::DETECTOR_GFTT;
    case DetectorType::kOrb:
      return v1::DETECTOR_ORB;
    case DetectorType::kSift:
      return v1::DETECTOR_SIFT;
  }
  return v1::DETECTOR_UNSPECIFIED;
}

absl::Status DepthFromProto(v1::DepthSource proto, DepthSource* out) {
  switch (proto) {
    case v1::DEPTH_SOURCE_UNSPECIFIED:
      return absl::OkStatus();
    case v1::DEPTH_SOURCE_SPARSE:
      *out = DepthSource::kSparse;
      return absl::OkStatus();
    case v1::DEPTH_SOURCE_STEREO_BM:
      *out = DepthSource::kStereoBm;
      return absl::OkStatus();
    case v1::DEPTH_SOURCE_STEREO_SGBM:
      *out = DepthSource::kStereoSgbm;
      return absl::OkStatus();
    default:
      break;
  }
  return absl::InvalidArgumentError(
      absl::StrCat("options.depth has unknown value ", static_cast<int>(proto)));
}

v1::DepthSource DepthToProto(DepthSource depth) {
  switch (depth) {
    case DepthSource::kSparse:
      return v1::DEPTH_SOURCE_SPARSE;
    case DepthSource::kStereoBm:
      return v1::DEPTH_SOURCE_STEREO_BM;
    case DepthSource::kStereoSgbm:
      return v1::DEPTH_SOURCE_STEREO_SGBM;
  }
  return v1::DEPTH_SOURCE_UNSPECIFIED;
}

absl::Status MatcherFromProto(v1::TemporalMatcher proto, TemporalMatcher* out) {
  switch (proto) {
    case v1::TEMPORAL_MATCHER_UNSPECIFIED:
      return absl::OkStatus();
    case v1::TEMPORAL_MATCHER_KLT:
      *out = TemporalMatcher::kKlt;
      return absl::OkStatus();
    case v1::TEMPORAL_MATCHER_DESCRIPTOR:
      *out = TemporalMatcher::kDescriptor;
      return absl::OkStatus();
    default:
      break;
  }
  return absl::InvalidArgumentError(
      absl::StrCat("options.temporal.matcher has unknown value ", static_cast<int>(proto)));
}

v1::TemporalMatcher MatcherToProto(TemporalMatcher matcher) {
  switch (matcher) {
    case TemporalMatcher::kKlt:
      return v1::TEMPORAL_MATCHER_KLT;
    case TemporalMatcher::kDescriptor:
      return v1::TEMPORAL_MATCHER_DESCRIPTOR;
  }
  return v1::TEMPORAL_MATCHER_UNSPECIFIED;
}

}  // namespace

absl::StatusOr<cv::Size> SizeFromProto(uint32_t width, uint32_t height, absl::string_view what) {
  // int32 range: OpenCV sizes are int; anything near it is refused later by
  // the pixel limit anyway.
  if (width == 0 || height == 0 || width > (1u << 20) || height > (1u << 20)) {
    return absl::InvalidArgumentError(
        absl::StrCat(what, " size ", width, "x", height, " is empty or out of range"));
  }
  return cv::Size(static_cast<int>(width), static_cast<int>(height));
}

// --- Calibration -----------------------------------------------------------

absl::StatusOr<StereoRig> RigFromProto(const v1::RectifiedCalibration& proto) {
  absl::StatusOr<cv::Size> size =
      SizeFromProto(proto.width(), proto.height(), "calibration.rectified");
  if (!size.ok()) return size.status();
  StereoRig rig;
  rig.fx = proto.fx();
  rig.fy = proto.fy();
  rig.cx = proto.cx();
  rig.cy = proto.cy();
  rig.baseline_m = proto.baseline_m();
  rig.image_size = *size;
  if (absl::Status s = rig.Validate(); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("calibration.rectified: ", s.message()));
  }
  return rig;
}

void RigToProto(const StereoRig& rig, v1::RectifiedCalibration* proto) {
  proto->set_fx(rig.fx);
  proto->set_fy(rig.fy);
  proto->set_cx(rig.cx);
  proto->set_cy(rig.cy);
  proto->set_baseline_m(rig.baseline_m);
  proto->set_width(static_cast<uint32_t>(rig.image_size.width));
  proto->set_height(static_cast<uint32_t>(rig.image_size.height));
}

absl::StatusOr<RawStereoCalibration> RawCalibrationFromProto(const v1::RawCalibration& proto) {
  RawStereoCalibration calib;
  absl::StatusOr<cv::Matx33d> k1 = Matrix3FromProto(proto.k1(), "calibration.raw.k1");
  if (!k1.ok()) return k1.status();
  absl::StatusOr<cv::Matx33d> k2 = Matrix3FromProto(proto.k2(), "calibration.raw.k2");
  if (!k2.ok()) return k2.status();
  absl::StatusOr<cv::Matx33d> r = Matrix3FromProto(proto.r(), "calibration.raw.r");
  if (!r.ok()) return r.status();
  absl::StatusOr<cv::Mat> d1 = DistortionFromProto(proto.d1(), "calibration.raw.d1");
  if (!d1.ok()) return d1.status();
  absl::StatusOr<cv::Mat> d2 = DistortionFromProto(proto.d2(), "calibration.raw.d2");
  if (!d2.ok()) return d2.status();
  if (proto.t_size() != 3) {
    return absl::InvalidArgumentError(
        absl::StrCat("calibration.raw.t has ", proto.t_size(), " values, expected 3"));
  }
  for (int i = 0; i < 3; ++i) {
    if (absl::Status s = CheckFinite(proto.t(i), "calibration.raw.t"); !s.ok()) return s;
    calib.T[i] = proto.t(i);
  }
  absl::StatusOr<cv::Size> size = SizeFromProto(proto.width(), proto.height(), "calibration.raw");
  if (!size.ok()) return size.status();
  calib.K1 = *k1;
  calib.K2 = *k2;
  calib.R = *r;
  calib.D1 = *d1;
  calib.D2 = *d2;
  calib.image_size = *size;
  if (absl::Status s = calib.Validate(); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("calibration.raw: ", s.message()));
  }
  return calib;
}

void RawCalibrationToProto(const RawStereoCalibration& calib, v1::RawCalibration* proto) {
  Matrix3ToProto(calib.K1, proto->mutable_k1());
  Matrix3ToProto(calib.K2, proto->mutable_k2());
  Matrix3ToProto(calib.R, proto->mutable_r());
  DistortionToProto(calib.D1, proto->mutable_d1());
  DistortionToProto(calib.D2, proto->mutable_d2());
  proto->clear_t();
  for (int i = 0; i < 3; ++i) proto->add_t(calib.T[i]);
  proto->set_width(static_cast<uint32_t>(calib.image_size.width));
  proto->set_height(static_cast<uint32_t>(calib.image_size.height));
}

// --- Options ---------------------------------------------------------------

// Copies one optional field when it is set: VO_APPLY(proto.features(),
// fast_threshold, options->features) -> options->features.fast_threshold.
#define VO_APPLY(msg, field, dst)                         \
  do {                                                    \
    if ((msg).has_##field()) (dst).field = (msg).field(); \
  } while (0)

absl::Status ApplyOptionsProto(const v1::OdometryOptions& proto, StereoOdometryOptions* options) {
  const v1::FeatureOptions& f = proto.features();
  if (absl::Status s = DetectorFromProto(f.detector(), &options->features.detector); !s.ok()) {
    return s;
  }
  VO_APPLY(f, bucket_width_px, options->features);
  VO_APPLY(f, bucket_height_px, options->features);
  VO_APPLY(f, max_features_per_bucket, options->features);
  VO_APPLY(f, fast_threshold, options->features);
  VO_APPLY(f, min_distance_px, options->features);
  VO_APPLY(f, border_px, options->features);

  if (absl::Status s = DepthFromProto(proto.depth(), &options->depth); !s.ok()) return s;

  const v1::StereoMatchOptions& st = proto.stereo();
  VO_APPLY(st, patch_radius_px, options->stereo);
  VO_APPLY(st, min_disparity_px, options->stereo);
  VO_APPLY(st, max_disparity_px, options->stereo);
  VO_APPLY(st, max_mean_abs_diff, options->stereo);
  VO_APPLY(st, uniqueness_ratio, options->stereo);
  VO_APPLY(st, max_lr_error_px, options->stereo);

  const v1::DenseStereoOptions& d = proto.dense();
  VO_APPLY(d, num_disparities, options->dense);
  VO_APPLY(d, block_size, options->dense);

  const v1::TemporalOptions& t = proto.temporal();
  if (absl::Status s = MatcherFromProto(t.matcher(), &options->temporal.matcher); !s.ok()) {
    return s;
  }
  VO_APPLY(t, klt_window_px, options->temporal);
  VO_APPLY(t, klt_pyramid_levels, options->temporal);
  VO_APPLY(t, klt_max_iterations, options->temporal);
  VO_APPLY(t, max_circular_error_px, options->temporal);
  VO_APPLY(t, max_row_error_px, options->temporal);
  VO_APPLY(t, ratio, options->temporal);
  VO_APPLY(t, warped_templates, options->temporal);
  VO_APPLY(t, road_below_camera_m, options->temporal);

  const v1::RansacOptions& r = proto.ransac();
  VO_APPLY(r, max_iterations, options->ransac);
  VO_APPLY(r, inlier_threshold_px, options->ransac);
  VO_APPLY(r, confidence, options->ransac);
  VO_APPLY(r, seed, options->ransac);

  const v1::RefinementOptions& g = proto.refinement();
  VO_APPLY(g, max_iterations, options->refinement);
  VO_APPLY(g, huber_px, options->refinement);
  VO_APPLY(g, final_inlier_threshold_px, options->refinement);

  const v1::KeyframeOptions& k = proto.keyframe();
  VO_APPLY(k, min_translation_m, options->keyframe);
  VO_APPLY(k, min_rotation_deg, options->keyframe);

  const v1::SelfCalibrationOptions& c = proto.self_calibration();
  VO_APPLY(c, estimate_disparity_offset, options->self_calibration);
  VO_APPLY(c, initial_disparity_offset_px, options->self_calibration);
  VO_APPLY(c, prior_information, options->self_calibration);
  VO_APPLY(c, max_disparity_offset_px, options->self_calibration);
  VO_APPLY(c, estimate_radial_distortion, options->self_calibration);

  VO_APPLY(proto, min_inliers, *options);
  VO_APPLY(proto, max_depth_baselines, *options);
  VO_APPLY(proto, max_acceleration_mps2, *options);
  return absl::OkStatus();
}

#undef VO_APPLY

void OptionsToProto(const StereoOdometryOptions& o, v1::OdometryOptions* proto) {
  v1::FeatureOptions* f = proto->mutable_features();
  f->set_detector(DetectorToProto(o.features.detector));
  f->set_bucket_width_px(o.features.bucket_width_px);
  f->set_bucket_height_px(o.features.bucket_height_px);
  f->set_max_features_per_bucket(o.features.max_features_per_bucket);
  f->set_fast_threshold(o.features.fast_threshold);
  f->set_min_distance_px(o.features.min_distance_px);
  f->set_border_px(o.features.border_px);

  proto->set_depth(DepthToProto(o.depth));

  v1::StereoMatchOptions* st = proto->mutable_stereo();
  st->set_patch_radius_px(o.stereo.patch_radius_px);
  st->set_min_disparity_px(o.stereo.min_disparity_px);
  st->set_max_disparity_px(o.stereo.max_disparity_px);
  st->set_max_mean_abs_diff(o.stereo.max_mean_abs_diff);
  st->set_uniqueness_ratio(o.stereo.uniqueness_ratio);
  st->set_max_lr_error_px(o.stereo.max_lr_error_px);

  v1::DenseStereoOptions* d = proto->mutable_dense();
  d->set_num_disparities(o.dense.num_disparities);
  d->set_block_size(o.dense.block_size);

  v1::TemporalOptions* t = proto->mutable_temporal();
  t->set_matcher(MatcherToProto(o.temporal.matcher));
  t->set_klt_window_px(o.temporal.klt_window_px);
  t->set_klt_pyramid_levels(o.temporal.klt_pyramid_levels);
  t->set_klt_max_iterations(o.temporal.klt_max_iterations);
  t->set_max_circular_error_px(o.temporal.max_circular_error_px);
  t->set_max_row_error_px(o.temporal.max_row_error_px);
  t->set_ratio(o.temporal.ratio);
  t->set_warped_templates(o.temporal.warped_templates);
  t->set_road_below_camera_m(o.temporal.road_below_camera_m);

  v1::RansacOptions* r = proto->mutable_ransac();
  r->set_max_iterations(o.ransac.max_iterations);
  r->set_inlier_threshold_px(o.ransac.inlier_threshold_px);
  r->set_confidence(o.ransac.confidence);
  r->set_seed(o.ransac.seed);

  v1::RefinementOptions* g = proto->mutable_refinement();
  g->set_max_iterations(o.refinement.max_iterations);
  g->set_huber_px(o.refinement.huber_px);
  g->set_final_inlier_threshold_px(o.refinement.final_inlier_threshold_px);

  v1::KeyframeOptions* k = proto->mutable_keyframe();
  k->set_min_translation_m(o.keyframe.min_translation_m);
  k->set_min_rotation_deg(o.keyframe.min_rotation_deg);

  v1::SelfCalibrationOptions* c = proto->mutable_self_calibration();
  c->set_estimate_disparity_offset(o.self_calibration.estimate_disparity_offset);
  c->set_initial_disparity_offset_px(o.self_calibration.initial_disparity_offset_px);
  c->set_prior_information(o.self_calibration.prior_information);
  c->set_max_disparity_offset_px(o.self_calibration.max_disparity_offset_px);
  c->set_estimate_radial_distortion(o.self_calibration.estimate_radial_distortion);

  proto->set_min_inliers(o.min_inliers);
  proto->set_max_depth_baselines(o.max_depth_baselines);
  proto->set_max_acceleration_mps2(o.max_acceleration_mps2);
}

// --- Geometry --------------------------------------------------------------

absl::StatusOr<Rigid3d> Rigid3FromProto(const v1::Rigid3& proto, absl::string_view what,
                                        Quaternion quaternion) {
  Eigen::Quaterniond q = Eigen::Quaterniond::Identity();
  if (proto.has_rotation()) {
    const v1::Quaternion& r = proto.rotation();
    q = Eigen::Quaterniond(r.w(), r.x(), r.y(), r.z());
    if (!q.coeffs().allFinite() || q.norm() < 1e-9) {
      return absl::InvalidArgumentError(absl::StrCat(what, ".rotation (", r.w(), ", ", r.x(), ", ",
                                                     r.y(), ", ", r.z(),
                                                     ") is not a finite non-zero quaternion"));
    }
  }
  const Eigen::Vector3d t(proto.translation().x(), proto.translation().y(),
                          proto.translation().z());
  if (!t.allFinite()) {
    return absl::InvalidArgumentError(absl::StrCat(what, ".translation is not finite"));
  }
  if (quaternion == Quaternion::kAsSent) {
    Rigid3d pose;
    pose.rotation = q;  // normalising again could change the last bit
    pose.translation = t;
    return pose;
  }
  return Rigid3d(q, t);  // normalises q
}

void Rigid3ToProto(const Rigid3d& pose, v1::Rigid3* proto) {
  v1::Quaternion* q = proto->mutable_rotation();
  q->set_w(pose.rotation.w());
  q->set_x(pose.rotation.x());
  q->set_y(pose.rotation.y());
  q->set_z(pose.rotation.z());
  v1::Vector3* t = proto->mutable_translation();
  t->set_x(pose.translation.x());
  t->set_y(pose.translation.y());
  t->set_z(pose.translation.z());
}

v1::TrackingState TrackingStateToProto(TrackingState state) {
  switch (state) {
    case TrackingState::kInitializing:
      return v1::TRACKING_STATE_INITIALIZING;
    case TrackingState::kTracking:
      return v1::TRACKING_STATE_TRACKING;
    case TrackingState::kLost:
      return v1::TRACKING_STATE_LOST;
  }
  return v1::TRACKING_STATE_UNSPECIFIED;
}

TrackingState TrackingStateFromProto(v1::TrackingState state) {
  switch (state) {
    case v1::TRACKING_STATE_INITIALIZING:
      return TrackingState::kInitializing;
    case v1::TRACKING_STATE_TRACKING:
      return TrackingState::kTracking;
    default:
      break;
  }
  return TrackingState::kLost;
}

}  // namespace vo::wire
