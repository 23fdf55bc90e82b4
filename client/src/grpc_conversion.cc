#include "vo/client/grpc_conversion.h"

#include <cstring>
#include <utility>
#include <vector>

#include <opencv2/imgcodecs.hpp>

#include "absl/strings/str_cat.h"

namespace vo::client {
namespace {

namespace v1 = ::vo::v1;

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

v1::Detector DetectorToProto(DetectorType type) {
  switch (type) {
    case DetectorType::kFast: return v1::DETECTOR_FAST;
    case DetectorType::kGftt: return v1::DETECTOR_GFTT;
    case DetectorType::kOrb: return v1::DETECTOR_ORB;
    case DetectorType::kSift: return v1::DETECTOR_SIFT;
  }
  return v1::DETECTOR_UNSPECIFIED;
}

v1::DepthSource DepthToProto(DepthSource depth) {
  switch (depth) {
    case DepthSource::kSparse: return v1::DEPTH_SOURCE_SPARSE;
    case DepthSource::kStereoBm: return v1::DEPTH_SOURCE_STEREO_BM;
    case DepthSource::kStereoSgbm: return v1::DEPTH_SOURCE_STEREO_SGBM;
  }
  return v1::DEPTH_SOURCE_UNSPECIFIED;
}

v1::TemporalMatcher MatcherToProto(TemporalMatcher matcher) {
  switch (matcher) {
    case TemporalMatcher::kKlt: return v1::TEMPORAL_MATCHER_KLT;
    case TemporalMatcher::kDescriptor: return v1::TEMPORAL_MATCHER_DESCRIPTOR;
  }
  return v1::TEMPORAL_MATCHER_UNSPECIFIED;
}

v1::ImageEncoding EncodingToProto(FrameEncoding encoding) {
  switch (encoding) {
    case FrameEncoding::kPng: return v1::IMAGE_ENCODING_PNG;
    case FrameEncoding::kRaw: return v1::IMAGE_ENCODING_GRAY8;
    case FrameEncoding::kJpeg: return v1::IMAGE_ENCODING_JPEG;
  }
  return v1::IMAGE_ENCODING_UNSPECIFIED;
}

}  // namespace

absl::StatusOr<FrameEncoding> ParseFrameEncoding(absl::string_view name) {
  if (name == "png") return FrameEncoding::kPng;
  if (name == "raw" || name == "gray8") return FrameEncoding::kRaw;
  if (name == "jpeg" || name == "jpg") return FrameEncoding::kJpeg;
  return absl::InvalidArgumentError(
      absl::StrCat("unknown encoding '", name, "' (choose png, raw or jpeg)"));
}

absl::string_view ToString(FrameEncoding encoding) {
  switch (encoding) {
    case FrameEncoding::kPng: return "png";
    case FrameEncoding::kRaw: return "raw";
    case FrameEncoding::kJpeg: return "jpeg";
  }
  return "unknown";
}

absl::Status FromGrpcStatus(const grpc::Status& status) {
  if (status.ok()) return absl::OkStatus();
  return absl::Status(static_cast<absl::StatusCode>(status.error_code()),
                      status.error_message());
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

absl::StatusOr<StereoRig> RigFromProto(const v1::RectifiedCalibration& proto) {
  StereoRig rig;
  rig.fx = proto.fx();
  rig.fy = proto.fy();
  rig.cx = proto.cx();
  rig.cy = proto.cy();
  rig.baseline_m = proto.baseline_m();
  rig.image_size = cv::Size(static_cast<int>(proto.width()), static_cast<int>(proto.height()));
  if (absl::Status s = rig.Validate(); !s.ok()) return s;
  return rig;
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
  proto->set_min_inliers(o.min_inliers);
  proto->set_max_depth_baselines(o.max_depth_baselines);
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

absl::StatusOr<Rigid3d> Rigid3FromProto(const v1::Rigid3& proto) {
  Rigid3d pose;
  if (proto.has_rotation()) {
    const v1::Quaternion& r = proto.rotation();
    // Kept exactly as sent (the server sends unit quaternions): normalising
    // again could change the last bit and break byte-identical outputs.
    pose.rotation = Eigen::Quaterniond(r.w(), r.x(), r.y(), r.z());
    if (!pose.rotation.coeffs().allFinite() || pose.rotation.norm() < 1e-9) {
      return absl::InvalidArgumentError("pose rotation is not a finite non-zero quaternion");
    }
  }
  pose.translation = Eigen::Vector3d(proto.translation().x(), proto.translation().y(),
                                     proto.translation().z());
  if (!pose.translation.allFinite()) {
    return absl::InvalidArgumentError("pose translation is not finite");
  }
  return pose;
}

TrackingState TrackingStateFromProto(v1::TrackingState state) {
  switch (state) {
    case v1::TRACKING_STATE_INITIALIZING: return TrackingState::kInitializing;
    case v1::TRACKING_STATE_TRACKING: return TrackingState::kTracking;
    default: break;
  }
  return TrackingState::kLost;
}

absl::StatusOr<v1::Image> EncodeImage(const cv::Mat& gray, FrameEncoding encoding,
                                      int jpeg_quality) {
  if (gray.empty() || gray.type() != CV_8UC1) {
    return absl::InvalidArgumentError("only non-empty 8-bit grey images can be sent");
  }
  v1::Image image;
  image.set_encoding(EncodingToProto(encoding));
  image.set_width(static_cast<uint32_t>(gray.cols));
  image.set_height(static_cast<uint32_t>(gray.rows));
  if (encoding == FrameEncoding::kRaw) {
    std::string* data = image.mutable_data();
    data->resize(static_cast<size_t>(gray.cols) * gray.rows);
    const cv::Mat packed = gray.isContinuous() ? gray : gray.clone();
    std::memcpy(data->data(), packed.data, data->size());
    return image;
  }
  std::vector<uchar> bytes;
  std::vector<int> params;
  if (encoding == FrameEncoding::kJpeg) params = {cv::IMWRITE_JPEG_QUALITY, jpeg_quality};
  try {
    if (!cv::imencode(encoding == FrameEncoding::kPng ? ".png" : ".jpg", gray, bytes, params)) {
      return absl::InternalError("image encoding failed");
    }
  } catch (const cv::Exception& e) {
    return absl::InternalError(absl::StrCat("image encoding failed: ", e.what()));
  }
  image.set_data(std::string(bytes.begin(), bytes.end()));
  return image;
}

v1::Image EncodedImage(std::string bytes, FrameEncoding encoding) {
  v1::Image image;
  image.set_encoding(EncodingToProto(encoding));
  image.set_data(std::move(bytes));
  return image;
}

absl::StatusOr<v1::Frame> FrameToProto(const StereoFrame& frame, FrameEncoding encoding,
                                       int jpeg_quality) {
  v1::Frame proto;
  proto.set_timestamp_ns(frame.timestamp_ns);
  absl::StatusOr<v1::Image> left = EncodeImage(frame.left, encoding, jpeg_quality);
  if (!left.ok()) return left.status();
  absl::StatusOr<v1::Image> right = EncodeImage(frame.right, encoding, jpeg_quality);
  if (!right.ok()) return right.status();
  *proto.mutable_left() = *std::move(left);
  *proto.mutable_right() = *std::move(right);
  if (!frame.disparity.empty()) {
    if (frame.disparity.type() != CV_32FC1) {
      return absl::InvalidArgumentError("disparity must be CV_32FC1");
    }
    static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__,
                  "disparity maps are little-endian float32 on the wire");
    const cv::Mat packed = frame.disparity.isContinuous() ? frame.disparity
                                                          : frame.disparity.clone();
    v1::DisparityMap* d = proto.mutable_disparity();
    d->set_width(static_cast<uint32_t>(packed.cols));
    d->set_height(static_cast<uint32_t>(packed.rows));
    d->set_data(std::string(reinterpret_cast<const char*>(packed.data),
                            packed.total() * sizeof(float)));
  }
  return proto;
}

absl::StatusOr<TrackResult> TrackResultFromProto(const v1::PoseUpdate& update) {
  if (update.has_error()) return FrameErrorFromProto(update);
  TrackResult r;
  r.timestamp_ns = update.timestamp_ns();
  r.state = TrackingStateFromProto(update.state());
  absl::StatusOr<Rigid3d> prev_from_curr = Rigid3FromProto(update.prev_from_curr());
  if (!prev_from_curr.ok()) return prev_from_curr.status();
  absl::StatusOr<Rigid3d> world_from_cam = Rigid3FromProto(update.world_from_cam());
  if (!world_from_cam.ok()) return world_from_cam.status();
  r.prev_from_curr = *prev_from_curr;
  r.world_from_cam = *world_from_cam;
  const v1::TrackStats& s = update.stats();
  r.num_features = s.num_features();
  r.num_stereo_matches = s.num_stereo_matches();
  r.num_temporal_matches = s.num_temporal_matches();
  r.num_inliers = s.num_inliers();
  r.reprojection_rmse_px = s.reprojection_rmse_px();
  r.is_keyframe = s.is_keyframe();
  r.message = s.message();
  const v1::StageTimings& t = update.timings();
  r.timings.pyramid_ms = t.pyramid_ms();
  r.timings.detect_ms = t.detect_ms();
  r.timings.stereo_ms = t.stereo_ms();
  r.timings.temporal_ms = t.temporal_ms();
  r.timings.motion_ms = t.motion_ms();
  r.timings.total_ms = t.total_ms();
  return r;
}

absl::Status FrameErrorFromProto(const v1::PoseUpdate& update) {
  if (!update.has_error()) return absl::OkStatus();
  int code = update.error().code();
  if (code <= 0 || code > 16) code = static_cast<int>(absl::StatusCode::kUnknown);
  return absl::Status(static_cast<absl::StatusCode>(code), update.error().message());
}

}  // namespace vo::client
