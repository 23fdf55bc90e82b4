#ifndef VO_CORE_TESTS_TEST_SUPPORT_H_
#define VO_CORE_TESTS_TEST_SUPPORT_H_

#include <gmock/gmock.h>

#include <initializer_list>
#include <opencv2/core.hpp>
#include <optional>
#include <string>

#include "vo/core/rigid3.h"

namespace vo::testing {

// An 8-bit texture that sums uniform noise on grids of these cell sizes,
// each cubic-interpolated up: large blotches and fine grain, like a street
// scene's surfaces (fixed seed, deterministic).
cv::Mat NoiseTexture(int width, int height, uint32_t seed, std::initializer_list<int> cells);

// Rotation angle (deg) and translation distance (m) between two poses.
double RotationErrorDeg(const Rigid3d& a, const Rigid3d& b);
double TranslationError(const Rigid3d& a, const Rigid3d& b);

// Matches when the rotation differs by at most max_rot_deg and the translation
// by at most max_trans_m.
MATCHER_P3(Rigid3dNear, expected, max_rot_deg, max_trans_m, "") {
  const double r = RotationErrorDeg(arg, expected);
  const double t = TranslationError(arg, expected);
  *result_listener << "rotation error " << r << " deg, translation error " << t << " m";
  return r <= max_rot_deg && t <= max_trans_m;
}

// ../shared/data/<name> relative to the source tree (or $VO_SHARED_DATA/<name>),
// if that folder exists. Tests that need it GTEST_SKIP() with a message naming
// the path when it returns nullopt.
std::optional<std::string> SharedDataDir(const std::string& name);

// The repository's own small fixtures: <source>/tests/data/<name>.
std::string RepoDataDir(const std::string& name);

// A fresh empty temporary folder under the test's build tree.
std::string MakeTempDir(const std::string& tag);

}  // namespace vo::testing

#endif  // VO_CORE_TESTS_TEST_SUPPORT_H_
