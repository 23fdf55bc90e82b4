#include "test_support.h"

#include <cstdlib>
#include <filesystem>
#include <random>

namespace vo::testing {

double RotationErrorDeg(const Rigid3d& a, const Rigid3d& b) {
  return (a.Inverse() * b).AngleRad() * 180.0 / M_PI;
}

double TranslationError(const Rigid3d& a, const Rigid3d& b) {
  return (a.translation - b.translation).norm();
}

std::optional<std::string> SharedDataDir(const std::string& name) {
  std::filesystem::path root;
  if (const char* env = std::getenv("VO_SHARED_DATA"); env != nullptr && *env != '\0') {
    root = env;
  } else {
    root = std::filesystem::path(VO_SOURCE_DIR) / ".." / "shared" / "data";
  }
  const std::filesystem::path dir = root / name;
  std::error_code ec;
  if (!std::filesystem::is_directory(dir, ec)) return std::nullopt;
  return std::filesystem::weakly_canonical(dir, ec).string();
}

std::string RepoDataDir(const std::string& name) {
  return (std::filesystem::path(VO_SOURCE_DIR) / "tests" / "data" / name).string();
}

std::string MakeTempDir(const std::string& tag) {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  std::string leaf = tag;
  if (info != nullptr) leaf += std::string("_") + info->test_suite_name() + "_" + info->name();
  const std::filesystem::path dir = std::filesystem::path(VO_BINARY_DIR) / "test_tmp" / leaf;
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir.string();
}

}  // namespace vo::testing
