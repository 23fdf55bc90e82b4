// Fuzzes vo::ParseKittiCalibration (calib.txt of a KITTI sequence, read by
// the client and by KittiSequence::Open) with arbitrary text, for both camera
// pairs.
//
// Invariants: an OK rig passes StereoRig::Validate (finite, fx, fy and
// baseline > 0) and carries the image size it was given; every error is
// InvalidArgument with a message; an empty image size never gives a rig.

#include <cstddef>
#include <cstdint>
#include <string>

#include "fuzz_util.h"
#include "vo/core/stereo_rig.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  // KITTI 00-02's image size, a small one (so principal points from other
  // rows fall outside it) and an empty one.
  const cv::Size sizes[] = {{1241, 376}, {64, 48}, {0, 0}};
  for (const vo::CameraPair pair : {vo::CameraPair::kGray, vo::CameraPair::kColor}) {
    for (const cv::Size& image_size : sizes) {
      const absl::StatusOr<vo::StereoRig> rig = vo::ParseKittiCalibration(text, pair, image_size);
      if (!rig.ok()) {
        vo::fuzz::CheckError(rig.status(), absl::StatusCode::kInvalidArgument,
                             "ParseKittiCalibration");
        continue;
      }
      vo::fuzz::Report("ParseKittiCalibration", absl::OkStatus());
      VO_FUZZ_CHECK(!image_size.empty(), "a rig for an empty image size");
      VO_FUZZ_CHECK(rig->image_size == image_size, "image size not kept");
      vo::fuzz::CheckRig(*rig);
    }
  }
  return 0;
}
