// Fuzzes vo::DecodeGrayImage, which turns the bytes of an image file (a
// KITTI frame on disk, or a PNG/JPEG a client sent) into an 8-bit grey
// cv::Mat. The work is done by OpenCV's codecs (libpng, libjpeg, ...), which
// are not instrumented; what this checks is that no codec failure escapes as
// an exception or a crash and that an OK result is what callers rely on.
//
// Invariants: an OK image is non-empty, 2-D, CV_8UC1 and continuous-readable;
// every error is InvalidArgument with a message that names the source.

#include <cstddef>
#include <cstdint>
#include <string>

#include "fuzz_util.h"
#include "vo/core/kitti_sequence.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string bytes(reinterpret_cast<const char*>(data), size);
  const absl::StatusOr<cv::Mat> image = vo::DecodeGrayImage(bytes, "fuzz.png");
  if (!image.ok()) {
    vo::fuzz::CheckError(image.status(), absl::StatusCode::kInvalidArgument, "DecodeGrayImage");
    VO_FUZZ_CHECK(image.status().message().find("fuzz.png") != absl::string_view::npos,
                  "error does not name the image");
    return 0;
  }
  vo::fuzz::Report("DecodeGrayImage", absl::OkStatus());
  vo::fuzz::CheckGrayImage(*image, "decoded image");
  // Touch every pixel, so a Mat whose header promises more than its buffer
  // holds is caught by ASan.
  const cv::Scalar sum = cv::sum(*image);
  VO_FUZZ_CHECK(sum[0] >= 0.0, "negative pixel sum");
  return 0;
}
