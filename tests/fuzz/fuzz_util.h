#ifndef VO_TESTS_FUZZ_FUZZ_UTIL_H_
#define VO_TESTS_FUZZ_FUZZ_UTIL_H_

// Helpers shared by the fuzz targets. An invariant that does not hold is a
// bug just like a crash: VO_FUZZ_CHECK prints what failed and aborts, which
// libFuzzer reports as a crash and saves the input.

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <opencv2/core.hpp>
#include <string>

#include "absl/status/status.h"
#include "vo/core/rigid3.h"
#include "vo/core/stereo_rig.h"

#define VO_FUZZ_CHECK(condition, what)                                                    \
  do {                                                                                    \
    if (!(condition)) {                                                                   \
      std::fprintf(stderr, "%s:%d: fuzz invariant failed: %s (%s)\n", __FILE__, __LINE__, \
                   #condition, std::string(what).c_str());                                \
      std::abort();                                                                       \
    }                                                                                     \
  } while (0)

namespace vo::fuzz {

// VO_FUZZ_VERBOSE=1 prints each outcome: run a target on one file to see what
// the code made of it (e.g. that a seed really parses).
inline bool Verbose() {
  static const bool verbose = std::getenv("VO_FUZZ_VERBOSE") != nullptr;
  return verbose;
}

inline void Report(const char* what, const absl::Status& status) {
  if (Verbose()) std::fprintf(stderr, "%s: %s\n", what, status.ToString().c_str());
}

// Every error of a parser must say what is wrong, with a code callers can
// act on; `allowed` is the one code the function documents for bad content.
inline void CheckError(const absl::Status& status, absl::StatusCode allowed, const char* what) {
  Report(what, status);
  VO_FUZZ_CHECK(!status.ok(), "CheckError on an OK status");
  VO_FUZZ_CHECK(status.code() == allowed, status.ToString());
  VO_FUZZ_CHECK(!status.message().empty(), "error without a message");
}

inline void CheckRig(const StereoRig& rig) {
  VO_FUZZ_CHECK(rig.Validate().ok(), rig.Validate().ToString());
  VO_FUZZ_CHECK(std::isfinite(rig.fx) && std::isfinite(rig.fy) && std::isfinite(rig.cx) &&
                    std::isfinite(rig.cy) && std::isfinite(rig.baseline_m),
                "rig has a non-finite value");
  VO_FUZZ_CHECK(rig.fx > 0 && rig.fy > 0 && rig.baseline_m > 0, "rig has fx, fy or baseline <= 0");
}

inline void CheckPose(const Rigid3d& pose, const char* what) {
  VO_FUZZ_CHECK(pose.IsFinite(), what);
  VO_FUZZ_CHECK(std::abs(pose.rotation.norm() - 1.0) < 1e-9, what);
}

inline void CheckGrayImage(const cv::Mat& image, const char* what) {
  VO_FUZZ_CHECK(!image.empty(), what);
  VO_FUZZ_CHECK(image.type() == CV_8UC1, what);
  VO_FUZZ_CHECK(image.dims == 2 && image.rows > 0 && image.cols > 0, what);
}

}  // namespace vo::fuzz

#endif  // VO_TESTS_FUZZ_FUZZ_UTIL_H_
