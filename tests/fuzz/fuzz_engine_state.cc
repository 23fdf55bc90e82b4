// Fuzzes StereoOdometry::RestoreState, which reads checkpoint files from disk
// (vo_server --checkpoint_dir) that may be truncated, damaged or foreign.
//
// A valid snapshot of a small engine (96x64 images, three tracked frames) is
// built once; each input either is a snapshot itself or edits the valid one
// (overwrite, truncate or insert at an offset), so the mutations reach deep
// into the format without a seed corpus of megabyte snapshots.
//
// Invariants: a refused snapshot is InvalidArgument with a message and
// leaves the engine as it was (its own snapshot is unchanged); an accepted
// one saves back to the same bytes, and the engine then tracks a frame with
// a finite pose.

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <memory>
#include <opencv2/imgproc.hpp>
#include <string>

#include "fuzz_util.h"
#include "vo/core/stereo_odometry.h"

namespace {

vo::StereoRig SmallRig() {
  vo::StereoRig rig;
  rig.fx = rig.fy = 80.0;
  rig.cx = 48.0;
  rig.cy = 32.0;
  rig.baseline_m = 0.5;
  rig.image_size = cv::Size(96, 64);
  return rig;
}

// A textured frame seen from `shift_px` further along x; the right image is
// the left one shifted by a 4 px disparity.
vo::StereoFrame MakeFrame(int index) {
  static const cv::Mat texture = [] {
    cv::Mat t(64, 160, CV_8UC1);
    cv::RNG rng(7);
    rng.fill(t, cv::RNG::UNIFORM, 0, 256);
    cv::GaussianBlur(t, t, cv::Size(5, 5), 1.2);
    return t;
  }();
  vo::StereoFrame frame;
  frame.timestamp_ns = int64_t{100000000} * index;
  const int x = 20 + index;
  frame.left = texture(cv::Rect(x, 0, 96, 64)).clone();
  frame.right = texture(cv::Rect(x + 4, 0, 96, 64)).clone();
  return frame;
}

std::unique_ptr<vo::StereoOdometry> NewEngine() {
  vo::StereoOdometryOptions options;
  options.num_threads = 1;
  options.features.bucket_width_px = 32;
  options.features.bucket_height_px = 32;
  options.features.border_px = 8;
  options.min_inliers = 6;
  auto odo = vo::StereoOdometry::Create(SmallRig(), options);
  VO_FUZZ_CHECK(odo.ok(), odo.status().ToString());
  return std::move(*odo);
}

const std::string& ValidState() {
  static const std::string state = [] {
    auto odo = NewEngine();
    for (int i = 0; i < 3; ++i) VO_FUZZ_CHECK(odo->Track(MakeFrame(i)).ok(), "seed frame");
    return odo->SaveState();
  }();
  return state;
}

std::string Mutate(const uint8_t* data, size_t size) {
  const std::string& valid = ValidState();
  if (size < 5) return std::string(reinterpret_cast<const char*>(data), size);
  uint32_t offset = 0;
  std::memcpy(&offset, data, 4);
  const uint8_t mode = data[4] % 4;
  const std::string payload(reinterpret_cast<const char*>(data) + 5, size - 5);
  std::string out = valid;
  const size_t at = offset % (valid.size() + 1);
  switch (mode) {
    case 0:  // overwrite
      out.replace(at, std::min(payload.size(), out.size() - at), payload);
      break;
    case 1:  // truncate, then append the payload
      out.resize(at);
      out += payload;
      break;
    case 2:  // insert
      out.insert(at, payload);
      break;
    default:  // the input is the snapshot
      out = payload;
      break;
  }
  return out;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string state = Mutate(data, size);
  auto odo = NewEngine();
  VO_FUZZ_CHECK(odo->Track(MakeFrame(0)).ok(), "first frame");
  const std::string before = odo->SaveState();

  const absl::Status restored = odo->RestoreState(state);
  if (!restored.ok()) {
    vo::fuzz::CheckError(restored, absl::StatusCode::kInvalidArgument, "RestoreState");
    VO_FUZZ_CHECK(odo->SaveState() == before, "a refused snapshot changed the engine");
    return 0;
  }
  VO_FUZZ_CHECK(odo->SaveState() == state, "an accepted snapshot does not save back the same");
  // Timestamps must increase: track a frame well after anything restored.
  vo::StereoFrame next = MakeFrame(3);
  next.timestamp_ns = INT64_MAX;
  const absl::StatusOr<vo::TrackResult> r = odo->Track(next);
  if (r.ok()) {
    vo::fuzz::CheckPose(r->world_from_cam, "pose after restore");
  } else {
    // Only the timestamp check may refuse it (a restored last timestamp of
    // INT64_MAX), or OpenCV failing is reported as Internal.
    VO_FUZZ_CHECK(r.status().code() == absl::StatusCode::kFailedPrecondition ||
                      r.status().code() == absl::StatusCode::kInternal,
                  r.status().ToString());
  }
  return 0;
}
