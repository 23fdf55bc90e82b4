#include "test_support.h"

#include <cstdlib>
#include <filesystem>
#include <opencv2/imgproc.hpp>
#include <random>

namespace vo::testing {

cv::Mat NoiseTexture(int width, int height, uint32_t seed, std::initializer_list<int> cells) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> uni(0.f, 1.f);
  cv::Mat sum = cv::Mat::zeros(height, width, CV_32F);
  for (int cell : cells) {
    cv::Mat coarse(height / cell + 2, width / cell + 2, CV_32F);
    for (int y = 0; y < coarse.rows; ++y)
      for (int x = 0; x < coarse.cols; ++x) coarse.at<float>(y, x) = uni(rng);
    cv::Mat up;
    cv::resize(coarse, up, cv::Size(coarse.cols * cell, coarse.rows * cell), 0, 0, cv::INTER_CUBIC);
    sum += up(cv::Rect(0, 0, width, height));
  }
  cv::Mat out;
  sum.convertTo(out, CV_8U, 255.0 / static_cast<double>(cells.size()));
  return out;
}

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
