// Calibration, options and poses across the wire (vo/wire/core_conversion.h):
// round trips, defaults for unset fields, and refusals that name the field.

#include "vo/wire/core_conversion.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>

namespace vo::wire {
namespace {

namespace v1 = ::vo::v1;
using ::testing::HasSubstr;

TEST(OptionsProto, ResolvedOptionsReadBackToTheSameOptions) {
  StereoOdometryOptions options;
  options.features.detector = DetectorType::kOrb;
  options.features.fast_threshold = 11;
  options.depth = DepthSource::kStereoBm;
  options.temporal.matcher = TemporalMatcher::kDescriptor;
  options.ransac.seed = 12345678901ull;
  options.keyframe.min_rotation_deg = 0.25;
  options.min_inliers = 20;
  options.self_calibration.estimate_disparity_offset = false;
  options.self_calibration.initial_disparity_offset_px = 0.4;
  options.self_calibration.estimate_radial_distortion = false;
  options.max_acceleration_mps2 = 0.0;  // off: a value that differs from the default
  options.temporal.warped_templates = false;
  options.temporal.road_below_camera_m = 0.0;  // off
  v1::OdometryOptions proto;
  OptionsToProto(options, &proto);

  StereoOdometryOptions back;  // defaults, every field overwritten
  ASSERT_TRUE(ApplyOptionsProto(proto, &back).ok());
  v1::OdometryOptions again;
  OptionsToProto(back, &again);
  EXPECT_EQ(proto.SerializeAsString(), again.SerializeAsString());
  EXPECT_EQ(back.features.detector, DetectorType::kOrb);
  EXPECT_EQ(back.ransac.seed, 12345678901ull);
  EXPECT_FALSE(back.temporal.warped_templates);
  EXPECT_EQ(back.temporal.road_below_camera_m, 0.0);
  EXPECT_EQ(back.depth, DepthSource::kStereoBm);
  EXPECT_FALSE(back.self_calibration.estimate_disparity_offset);
  EXPECT_EQ(back.self_calibration.initial_disparity_offset_px, 0.4);
  EXPECT_FALSE(back.self_calibration.estimate_radial_distortion);
  EXPECT_EQ(back.max_acceleration_mps2, 0.0);
}

TEST(OptionsProto, UnsetFieldsKeepDefaultsAndUnknownEnumsAreRefused) {
  v1::OdometryOptions proto;
  proto.mutable_stereo()->set_max_disparity_px(96);
  StereoOdometryOptions options;
  ASSERT_TRUE(ApplyOptionsProto(proto, &options).ok());
  EXPECT_EQ(options.stereo.max_disparity_px, 96);
  EXPECT_EQ(options.stereo.patch_radius_px, StereoMatchOptions().patch_radius_px);
  EXPECT_EQ(options.features.detector, FeatureOptions().detector);
  // Old clients send no self_calibration: the engine still estimates; nor
  // an acceleration limit: the engine keeps its default.
  EXPECT_TRUE(options.self_calibration.estimate_disparity_offset);
  EXPECT_TRUE(options.self_calibration.estimate_radial_distortion);
  EXPECT_EQ(options.max_acceleration_mps2, StereoOdometryOptions().max_acceleration_mps2);

  proto.set_depth(static_cast<v1::DepthSource>(42));
  const absl::Status s = ApplyOptionsProto(proto, &options);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(s.message(), HasSubstr("options.depth has unknown value 42"));
}

TEST(Rigid3Proto, NormalisesAndRejectsBadValues) {
  v1::Rigid3 proto;
  proto.mutable_rotation()->set_w(2.0);  // identity, scaled
  proto.mutable_translation()->set_z(1.5);
  absl::StatusOr<Rigid3d> pose = Rigid3FromProto(proto, "world_from_cam0");
  ASSERT_TRUE(pose.ok());
  EXPECT_DOUBLE_EQ(pose->rotation.w(), 1.0);
  EXPECT_DOUBLE_EQ(pose->translation.z(), 1.5);
  EXPECT_TRUE(Rigid3FromProto(v1::Rigid3(), "p").ok());  // unset = identity

  v1::Rigid3 zero;
  zero.mutable_rotation();
  EXPECT_EQ(Rigid3FromProto(zero, "p").status().code(), absl::StatusCode::kInvalidArgument);
  v1::Rigid3 nan;
  nan.mutable_translation()->set_x(std::nan(""));
  EXPECT_THAT(Rigid3FromProto(nan, "world_from_cam0").status().message(),
              HasSubstr("world_from_cam0.translation is not finite"));
}

TEST(Rigid3Proto, AsSentKeepsTheQuaternionBitForBit) {
  // A unit quaternion whose renormalisation changes its last bits.
  const Eigen::Quaterniond q = Eigen::Quaterniond(0.3, 0.5, -0.2, 0.7).normalized();
  v1::Rigid3 proto;
  proto.mutable_rotation()->set_w(q.w());
  proto.mutable_rotation()->set_x(q.x());
  proto.mutable_rotation()->set_y(q.y());
  proto.mutable_rotation()->set_z(q.z());
  proto.mutable_translation()->set_x(0.25);
  absl::StatusOr<Rigid3d> exact = Rigid3FromProto(proto, "p", Quaternion::kAsSent);
  ASSERT_TRUE(exact.ok()) << exact.status();
  EXPECT_EQ(std::memcmp(exact->rotation.coeffs().data(), q.coeffs().data(), 4 * sizeof(double)), 0);
  v1::Rigid3 back;
  Rigid3ToProto(*exact, &back);
  EXPECT_EQ(back.SerializeAsString(), proto.SerializeAsString());

  proto.mutable_rotation()->set_w(std::nan(""));
  EXPECT_THAT(Rigid3FromProto(proto, "world_from_cam", Quaternion::kAsSent).status().message(),
              HasSubstr("world_from_cam.rotation"));
}

TEST(RigProto, RoundTripsAndNamesTheBadField) {
  StereoRig rig;
  rig.fx = 718.856;
  rig.fy = 718.856;
  rig.cx = 607.1928;
  rig.cy = 185.2157;
  rig.baseline_m = 0.5371657;
  rig.image_size = cv::Size(1241, 376);
  v1::RectifiedCalibration proto;
  RigToProto(rig, &proto);
  absl::StatusOr<StereoRig> back = RigFromProto(proto);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->fx, rig.fx);
  EXPECT_EQ(back->baseline_m, rig.baseline_m);
  EXPECT_EQ(back->image_size, rig.image_size);

  proto.set_baseline_m(-0.5);
  EXPECT_THAT(RigFromProto(proto).status().message(), HasSubstr("calibration.rectified"));
  proto.set_baseline_m(0.5);
  proto.set_width(0);
  EXPECT_THAT(RigFromProto(proto).status().message(),
              HasSubstr("calibration.rectified size 0x376 is empty or out of range"));
}

TEST(TrackingStateProto, RoundTripsAndUnknownReadsAsLost) {
  for (TrackingState s :
       {TrackingState::kInitializing, TrackingState::kTracking, TrackingState::kLost}) {
    EXPECT_EQ(TrackingStateFromProto(TrackingStateToProto(s)), s);
  }
  EXPECT_EQ(TrackingStateFromProto(static_cast<v1::TrackingState>(42)), TrackingState::kLost);
}

TEST(RawCalibrationFromProto, NamesTheBadField) {
  v1::RawCalibration raw;
  for (int i = 0; i < 9; ++i) raw.add_k1(i % 4 == 0 ? 1.0 : 0.0);
  *raw.mutable_k2() = raw.k1();
  *raw.mutable_r() = raw.k1();
  raw.add_t(-0.5);
  raw.add_t(0.0);
  raw.set_width(640);
  raw.set_height(480);
  raw.add_d1(0.1);
  raw.add_d1(0.0);
  raw.add_d1(0.0);  // 3 values: not an OpenCV model
  const absl::Status s = RawCalibrationFromProto(raw).status();
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(s.message(), HasSubstr("calibration.raw.d1 has 3 values"));
  raw.clear_d1();
  EXPECT_THAT(RawCalibrationFromProto(raw).status().message(),
              HasSubstr("calibration.raw.t has 2 values, expected 3"));
}

TEST(RawCalibrationProto, RoundTrips) {
  RawStereoCalibration calib;
  calib.K1 = cv::Matx33d(700, 0, 320, 0, 700, 240, 0, 0, 1);
  calib.K2 = calib.K1;
  calib.R = cv::Matx33d::eye();
  calib.D1 = (cv::Mat_<double>(1, 5) << 0.1, -0.05, 0.001, 0.002, 0.0);
  calib.D2 = calib.D1.clone();
  calib.T = cv::Vec3d(-0.5, 0.0, 0.0);
  calib.image_size = cv::Size(640, 480);
  v1::RawCalibration proto;
  RawCalibrationToProto(calib, &proto);
  absl::StatusOr<RawStereoCalibration> back = RawCalibrationFromProto(proto);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->K1, calib.K1);
  EXPECT_EQ(back->T, calib.T);
  EXPECT_EQ(back->image_size, calib.image_size);
  EXPECT_EQ(cv::norm(back->D1, calib.D1, cv::NORM_INF), 0.0);
}

}  // namespace
}  // namespace vo::wire
