// Fuzzes vo::LoadStereoCalibrationYaml (the raw stereo calibration a user
// points the client at) with arbitrary file contents. The core API takes a
// path, so the bytes go to an in-memory file (memfd) reached through
// /proc/self/fd/N; nothing touches the disk and runs do not interfere.
// OpenCV's FileStorage picks YAML, XML or JSON from the first bytes.
//
// Invariants: every error is InvalidArgument with a message (the file exists,
// so never NotFound); an OK calibration passes RawStereoCalibration::Validate.
// For an OK calibration of a small image the rectifier is built as well
// (stereoRectify + the undistortion maps, the server's path for a raw
// calibration): it either fails with InvalidArgument or gives a valid rig
// whose Rectify() works on images of the calibrated size.

#include <sys/mman.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <string>

#include "fuzz_util.h"
#include "vo/core/stereo_rig.h"

namespace {

// Rectification maps are 4 float images of the calibrated size: only build
// them for small images, or a calibration claiming 20000x20000 would be an
// out-of-memory report about the fuzz target rather than about the code.
constexpr int kMaxRectifyPixels = 320 * 240;

int MemFd() {
  static const int fd = [] {
    const int created = memfd_create("fuzz_stereo_yaml", 0);
    if (created < 0) {
      std::fprintf(stderr, "memfd_create failed: %s\n", std::strerror(errno));
      std::abort();
    }
    return created;
  }();
  return fd;
}

std::string WriteToMemFd(const uint8_t* data, size_t size) {
  const int fd = MemFd();
  VO_FUZZ_CHECK(ftruncate(fd, 0) == 0, "ftruncate");
  size_t written = 0;
  while (written < size) {
    const ssize_t n = pwrite(fd, data + written, size - written, static_cast<off_t>(written));
    VO_FUZZ_CHECK(n > 0, "pwrite");
    written += static_cast<size_t>(n);
  }
  return "/proc/self/fd/" + std::to_string(fd);
}

bool AllFinite(const cv::Mat& m) { return m.empty() || cv::checkRange(m); }

void CheckCalibration(const vo::RawStereoCalibration& calib) {
  VO_FUZZ_CHECK(calib.Validate().ok(), calib.Validate().ToString());
  VO_FUZZ_CHECK(cv::checkRange(cv::Mat(calib.K1)) && cv::checkRange(cv::Mat(calib.K2)) &&
                    cv::checkRange(cv::Mat(calib.R)) && cv::checkRange(cv::Mat(calib.T)),
                "non-finite K, R or T");
  VO_FUZZ_CHECK(AllFinite(calib.D1) && AllFinite(calib.D2), "non-finite distortion");
  VO_FUZZ_CHECK(calib.image_size.width > 0 && calib.image_size.height > 0, "empty image size");
}

void CheckRectifier(const vo::RawStereoCalibration& calib) {
  const absl::StatusOr<vo::StereoRectifier> rectifier = vo::StereoRectifier::Create(calib);
  if (!rectifier.ok()) {
    vo::fuzz::CheckError(rectifier.status(), absl::StatusCode::kInvalidArgument,
                         "StereoRectifier::Create");
    return;
  }
  vo::fuzz::Report("StereoRectifier::Create", absl::OkStatus());
  vo::fuzz::CheckRig(rectifier->rig());
  VO_FUZZ_CHECK(rectifier->rig().image_size == calib.image_size, "rectified size");
  const cv::Mat left(calib.image_size, CV_8UC1, cv::Scalar(100));
  const cv::Mat right(calib.image_size, CV_8UC1, cv::Scalar(150));
  cv::Mat left_out, right_out;
  const absl::Status s = rectifier->Rectify(left, right, &left_out, &right_out);
  VO_FUZZ_CHECK(s.ok(), s.ToString());
  VO_FUZZ_CHECK(left_out.size() == calib.image_size && right_out.size() == calib.image_size,
                "rectified image size");
  VO_FUZZ_CHECK(left_out.type() == CV_8UC1 && right_out.type() == CV_8UC1, "rectified type");
  // A wrong size must be refused, not remapped.
  const absl::Status wrong =
      rectifier->Rectify(cv::Mat(3, 2, CV_8UC1, cv::Scalar(0)), right, &left_out, &right_out);
  if (calib.image_size != cv::Size(2, 3)) {
    vo::fuzz::CheckError(wrong, absl::StatusCode::kInvalidArgument, "Rectify (wrong size)");
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = WriteToMemFd(data, size);
  const absl::StatusOr<vo::RawStereoCalibration> calib = vo::LoadStereoCalibrationYaml(path);
  if (!calib.ok()) {
    vo::fuzz::CheckError(calib.status(), absl::StatusCode::kInvalidArgument,
                         "LoadStereoCalibrationYaml");
    return 0;
  }
  vo::fuzz::Report("LoadStereoCalibrationYaml", absl::OkStatus());
  CheckCalibration(*calib);
  if (static_cast<int64_t>(calib->image_size.width) * calib->image_size.height <=
      kMaxRectifyPixels) {
    CheckRectifier(*calib);
  }
  return 0;
}
