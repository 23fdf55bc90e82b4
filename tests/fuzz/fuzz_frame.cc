// Fuzzes the server's path for one Track frame, on a serialized vo.v1.Frame:
// PrecheckFrame (run on the gRPC thread when the frame arrives), DecodeFrame
// (on a worker: PNG/JPEG/GRAY8 decoding, disparity map), the rectification a
// raw-calibration session adds, and the engine's Track() on the result, as
// Session::Decode and Session::Process do. The session is fixed: a 64x48
// rectified rig. No gRPC server runs; this is the code that sees the bytes.
//
// The engine is fed the frame twice, at the frame's timestamp_ns and then at
// its frame_index read as an int64 timestamp, so the fuzzer controls a pair
// of wire timestamps (repeated, going backwards, extreme values).
//
// Invariants:
//  - Precheck and decode errors are InvalidArgument with a message, and
//    DecodeFrame fails whenever PrecheckFrame does.
//  - A decoded frame has CV_8UC1 images of the session size (and a CV_32FC1
//    disparity map of that size when one was sent).
//  - Track() on a decoded frame either fails with InvalidArgument or
//    FailedPrecondition (timestamps) and a message, or returns finite poses;
//    the first frame is kInitializing and a timestamp that does not increase
//    is refused.

#include <google/protobuf/stubs/logging.h>

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <memory>
#include <string>

#include "fuzz_util.h"
#include "proto_conversion.h"
#include "vo/core/stereo_odometry.h"
#include "vo/core/stereo_rig.h"
#include "vo/v1/visual_odometry.pb.h"

namespace {

const cv::Size kImageSize(64, 48);

vo::StereoRig SessionRig() {
  vo::StereoRig rig;
  rig.fx = rig.fy = 60.0;
  rig.cx = 32.0;
  rig.cy = 24.0;
  rig.baseline_m = 0.5;
  rig.image_size = kImageSize;
  return rig;
}

// A raw calibration of a slightly rotated, distorted pair, rectified once:
// Rectify() is const, so sharing it across inputs keeps runs reproducible.
const vo::StereoRectifier& SessionRectifier() {
  static const vo::StereoRectifier* rectifier = [] {
    vo::RawStereoCalibration raw;
    raw.K1 = raw.K2 = cv::Matx33d(60, 0, 32, 0, 60, 24, 0, 0, 1);
    raw.D1 = (cv::Mat_<double>(1, 5) << -0.1, 0.01, 0, 0, 0);
    raw.D2 = raw.D1.clone();
    const double a = 0.002;  // radians about y
    raw.R = cv::Matx33d(std::cos(a), 0, std::sin(a), 0, 1, 0, -std::sin(a), 0, std::cos(a));
    raw.T = cv::Vec3d(-0.5, 0.001, 0.0);
    raw.image_size = kImageSize;
    absl::StatusOr<vo::StereoRectifier> created = vo::StereoRectifier::Create(raw);
    VO_FUZZ_CHECK(created.ok(), created.status().ToString());
    return new vo::StereoRectifier(*std::move(created));
  }();
  return *rectifier;
}

void CheckTrackError(const absl::Status& status) {
  vo::fuzz::Report("Track", status);
  VO_FUZZ_CHECK(status.code() == absl::StatusCode::kInvalidArgument ||
                    status.code() == absl::StatusCode::kFailedPrecondition,
                status.ToString());
  VO_FUZZ_CHECK(!status.message().empty(), "Track error without a message");
}

void CheckResult(const vo::TrackResult& result, int64_t timestamp_ns) {
  if (vo::fuzz::Verbose()) {
    std::fprintf(stderr, "Track: OK, state %d, %d features, %d inliers\n",
                 static_cast<int>(result.state), result.num_features, result.num_inliers);
  }
  VO_FUZZ_CHECK(result.timestamp_ns == timestamp_ns, "result timestamp");
  vo::fuzz::CheckPose(result.world_from_cam, "world_from_cam");
  vo::fuzz::CheckPose(result.prev_from_curr, "prev_from_curr");
  VO_FUZZ_CHECK(std::isfinite(result.reprojection_rmse_px) && result.reprojection_rmse_px >= 0,
                "reprojection_rmse_px");
  VO_FUZZ_CHECK(result.num_inliers >= 0 && result.num_inliers <= result.num_temporal_matches,
                "num_inliers");
  VO_FUZZ_CHECK(result.state != vo::TrackingState::kLost || !result.message.empty(),
                "kLost without a message");
}

void TrackTwice(const vo::StereoFrame& decoded, int64_t second_timestamp_ns) {
  // Defaults scaled down to a 64x48 image, so the small frames give enough
  // corners to reach stereo matching, KLT and the motion estimation.
  vo::StereoOdometryOptions options;
  options.num_threads = 1;
  options.features.bucket_width_px = 16;
  options.features.bucket_height_px = 16;
  options.features.max_features_per_bucket = 4;
  options.features.fast_threshold = 8;
  options.features.min_distance_px = 3;
  options.features.border_px = 5;
  options.stereo.patch_radius_px = 2;
  options.stereo.max_disparity_px = 32;
  options.temporal.klt_window_px = 7;
  options.temporal.klt_pyramid_levels = 1;
  options.min_inliers = 6;
  absl::StatusOr<std::unique_ptr<vo::StereoOdometry>> engine =
      vo::StereoOdometry::Create(SessionRig(), options);
  VO_FUZZ_CHECK(engine.ok(), engine.status().ToString());

  const absl::StatusOr<vo::TrackResult> first = (*engine)->Track(decoded);
  if (!first.ok()) {
    CheckTrackError(first.status());
    return;
  }
  CheckResult(*first, decoded.timestamp_ns);
  VO_FUZZ_CHECK(first->state == vo::TrackingState::kInitializing, "first frame state");

  vo::StereoFrame next = decoded;
  next.timestamp_ns = second_timestamp_ns;
  const absl::StatusOr<vo::TrackResult> second = (*engine)->Track(next);
  if (second_timestamp_ns <= decoded.timestamp_ns) {
    VO_FUZZ_CHECK(!second.ok() && second.status().code() == absl::StatusCode::kFailedPrecondition,
                  "a timestamp that does not increase was accepted");
  }
  if (!second.ok()) {
    CheckTrackError(second.status());
    return;
  }
  CheckResult(*second, second_timestamp_ns);
  VO_FUZZ_CHECK(second->state != vo::TrackingState::kInitializing, "second frame state");
}

}  // namespace

extern "C" int LLVMFuzzerInitialize(int* /*argc*/, char*** /*argv*/) {
  // Most mutations break the UTF-8 of session_id, and protobuf logs each
  // such parse failure; the failures themselves are expected.
  google::protobuf::SetLogHandler(nullptr);
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  vo::v1::Frame frame;
  if (!frame.ParseFromArray(data, static_cast<int>(size))) return 0;

  const absl::Status precheck = vo::server::PrecheckFrame(frame, kImageSize);
  if (!precheck.ok())
    vo::fuzz::CheckError(precheck, absl::StatusCode::kInvalidArgument, "PrecheckFrame");

  absl::StatusOr<vo::StereoFrame> decoded = vo::server::DecodeFrame(frame, kImageSize);
  if (!decoded.ok()) {
    vo::fuzz::CheckError(decoded.status(), absl::StatusCode::kInvalidArgument, "DecodeFrame");
    return 0;
  }
  vo::fuzz::Report("DecodeFrame", absl::OkStatus());
  VO_FUZZ_CHECK(precheck.ok(), "DecodeFrame accepted a frame PrecheckFrame refused");
  vo::fuzz::CheckGrayImage(decoded->left, "decoded left");
  vo::fuzz::CheckGrayImage(decoded->right, "decoded right");
  VO_FUZZ_CHECK(decoded->left.size() == kImageSize && decoded->right.size() == kImageSize,
                "decoded size");
  VO_FUZZ_CHECK(decoded->timestamp_ns == frame.timestamp_ns(), "decoded timestamp");
  if (frame.has_disparity()) {
    VO_FUZZ_CHECK(decoded->disparity.type() == CV_32FC1 && decoded->disparity.size() == kImageSize,
                  "decoded disparity");
  } else {
    VO_FUZZ_CHECK(decoded->disparity.empty(), "disparity without one sent");
  }

  // A raw-calibration session rectifies the decoded pair first.
  cv::Mat left, right;
  const absl::Status rectified =
      SessionRectifier().Rectify(decoded->left, decoded->right, &left, &right);
  VO_FUZZ_CHECK(rectified.ok(), rectified.ToString());
  VO_FUZZ_CHECK(left.size() == kImageSize && right.size() == kImageSize, "rectified size");

  uint64_t index = frame.frame_index();
  int64_t second_timestamp_ns = 0;
  std::memcpy(&second_timestamp_ns, &index, sizeof(index));
  TrackTwice(*decoded, second_timestamp_ns);
  return 0;
}
