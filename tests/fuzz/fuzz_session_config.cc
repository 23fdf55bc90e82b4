// Fuzzes what CreateSession does with a client's request before any frame
// arrives, on a serialized vo.v1.CreateSessionRequest: the calibration
// (RigFromProto, or RawCalibrationFromProto + StereoRectifier::Create), the
// engine options (ApplyOptionsProto over the defaults + Validate), the initial
// pose (Rigid3FromProto) and StereoOdometry::Create; then three frames of a
// textured synthetic scene through Track() with those options, since options
// that pass validation must not be able to break the engine.
//
// Only calibrations of at most kMaxPixels are built and tracked: the server
// refuses larger ones with --max_image_pixels (for a raw calibration that
// check must come before the rectification maps are built; see
// docs/ROBUSTNESS.md).
//
// Invariants: every refusal is InvalidArgument with a message; an accepted
// rig passes StereoRig::Validate; once Create has accepted rig and options,
// Track() on well-formed frames of the session's size never fails (an
// INTERNAL error there means validation let through options the engine
// cannot run) and gives finite poses.

#include <google/protobuf/stubs/logging.h>

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <opencv2/imgproc.hpp>
#include <optional>
#include <string>

#include "fuzz_util.h"
#include "proto_conversion.h"
#include "vo/core/options.h"
#include "vo/core/stereo_odometry.h"
#include "vo/core/stereo_rig.h"
#include "vo/v1/visual_odometry.pb.h"

namespace {

// 128x96: big enough for every option's minimum window, small enough to
// keep a few hundred executions per second.
constexpr int64_t kMaxPixels = 128 * 96;

// A fixed random texture, blurred so corners are stable, and the same scene
// moved by `shift_px` (a camera moving sideways in front of a wall).
cv::Mat Texture(cv::Size size, int shift_px) {
  cv::Mat noise(size.height, size.width + 16, CV_8UC1);
  cv::RNG rng(7);
  rng.fill(noise, cv::RNG::UNIFORM, 0, 256);
  cv::GaussianBlur(noise, noise, cv::Size(3, 3), 0.8);
  return noise(cv::Rect(8 + shift_px, 0, size.width, size.height)).clone();
}

// A refused request: checks the status and ends this input.
int Refused(const absl::Status& status, const char* what) {
  vo::fuzz::CheckError(status, absl::StatusCode::kInvalidArgument, what);
  return 0;
}

}  // namespace

extern "C" int LLVMFuzzerInitialize(int* /*argc*/, char*** /*argv*/) {
  google::protobuf::SetLogHandler(nullptr);
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  vo::v1::CreateSessionRequest request;
  if (!request.ParseFromArray(data, static_cast<int>(size))) return 0;

  vo::StereoRig rig;
  const vo::v1::Calibration& calibration = request.calibration();
  switch (calibration.model_case()) {
    case vo::v1::Calibration::kRectified: {
      absl::StatusOr<vo::StereoRig> r = vo::wire::RigFromProto(calibration.rectified());
      if (!r.ok()) return Refused(r.status(), "RigFromProto");
      vo::fuzz::CheckRig(*r);
      rig = *r;
      if (static_cast<int64_t>(rig.image_size.area()) > kMaxPixels) return 0;
      break;
    }
    case vo::v1::Calibration::kRaw: {
      absl::StatusOr<vo::RawStereoCalibration> raw =
          vo::wire::RawCalibrationFromProto(calibration.raw());
      if (!raw.ok()) return Refused(raw.status(), "RawCalibrationFromProto");
      VO_FUZZ_CHECK(raw->Validate().ok(), raw->Validate().ToString());
      if (static_cast<int64_t>(raw->image_size.area()) > kMaxPixels) return 0;
      absl::StatusOr<vo::StereoRectifier> rectifier = vo::StereoRectifier::Create(*raw);
      if (!rectifier.ok()) return Refused(rectifier.status(), "StereoRectifier::Create");
      vo::fuzz::CheckRig(rectifier->rig());
      rig = rectifier->rig();
      break;
    }
    default:
      return 0;
  }

  vo::StereoOdometryOptions options;
  options.num_threads = 1;  // the server sets it; results do not depend on it
  if (absl::Status s = vo::wire::ApplyOptionsProto(request.options(), &options); !s.ok()) {
    return Refused(s, "ApplyOptionsProto");
  }
  options.num_threads = 1;
  if (absl::Status s = options.Validate(); !s.ok()) return Refused(s, "Validate");

  vo::Rigid3d world_from_cam0;
  bool unit_rotation = true;
  if (request.has_world_from_cam0()) {
    absl::StatusOr<vo::Rigid3d> pose =
        vo::wire::Rigid3FromProto(request.world_from_cam0(), "world_from_cam0");
    if (!pose.ok()) return Refused(pose.status(), "Rigid3FromProto");
    VO_FUZZ_CHECK(pose->IsFinite(), "world_from_cam0");
    // Rigid3FromProto normalises, but a quaternion whose squared norm
    // overflows (a component of 1e200) normalises to zero; Create must then
    // refuse it (see docs/ROBUSTNESS.md).
    unit_rotation = std::abs(pose->rotation.norm() - 1.0) < 1e-9;
    world_from_cam0 = *pose;
  }

  absl::StatusOr<std::unique_ptr<vo::StereoOdometry>> engine =
      vo::StereoOdometry::Create(rig, options, world_from_cam0);
  VO_FUZZ_CHECK(unit_rotation || !engine.ok(), "Create accepted a non-unit initial rotation");
  // Create may still refuse options that do not fit this rig (image size).
  if (!engine.ok()) return Refused(engine.status(), "StereoOdometry::Create");
  vo::fuzz::Report("Create", absl::OkStatus());

  for (int i = 0; i < 3; ++i) {
    vo::StereoFrame frame;
    frame.timestamp_ns = 1000000000 + i * 100000000LL;
    frame.left = Texture(rig.image_size, i);
    frame.right = Texture(rig.image_size, i + 4);  // 4 px of disparity
    const absl::StatusOr<vo::TrackResult> result = (*engine)->Track(frame);
    VO_FUZZ_CHECK(result.ok(), result.status().ToString());
    vo::fuzz::CheckPose(result->world_from_cam, "world_from_cam");
    vo::fuzz::CheckPose(result->prev_from_curr, "prev_from_curr");
    if (vo::fuzz::Verbose()) {
      std::fprintf(stderr, "Track %d: state %d, %d features, %d inliers\n", i,
                   static_cast<int>(result->state), result->num_features, result->num_inliers);
    }
  }
  return 0;
}
