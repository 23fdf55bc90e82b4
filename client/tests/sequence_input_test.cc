#include "vo/client/sequence_input.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <string>

#include "test_support.h"

namespace vo::client {
namespace {

using ::testing::HasSubstr;
namespace fs = std::filesystem;

TEST(SequenceInput, OpensTheBundledKittiSample) {
  SequenceInputOptions options;
  options.dir = vo::testing::RepoDataDir("kitti00_sample");
  absl::StatusOr<SequenceInput> input = SequenceInput::Open(options);
  ASSERT_TRUE(input.ok()) << input.status();
  EXPECT_EQ(input->num_frames(), 30);
  EXPECT_NEAR(input->rig().baseline_m, 386.1448 / 718.856, 1e-9);
  EXPECT_EQ(input->rig().image_size, cv::Size(1241, 376));
  ASSERT_TRUE(input->ground_truth_path().has_value());
  EXPECT_EQ(fs::path(*input->ground_truth_path()).filename(), "poses.txt");
  EXPECT_FALSE(input->raw_calibration().has_value());
  absl::StatusOr<StereoFrame> frame = input->LoadFrame(29);
  ASSERT_TRUE(frame.ok()) << frame.status();
  EXPECT_EQ(frame->left.type(), CV_8UC1);
  EXPECT_EQ(frame->timestamp_ns, input->timestamps_ns()[29]);
}

TEST(SequenceInput, MissingFolderIsNotFoundNamingIt) {
  SequenceInputOptions options;
  options.dir = "/nonexistent/sequence";
  absl::StatusOr<SequenceInput> input = SequenceInput::Open(options);
  ASSERT_FALSE(input.ok());
  EXPECT_EQ(input.status().code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(input.status().message(), HasSubstr("/nonexistent/sequence"));
}

// A raw pair whose calibration needs no distortion correction: two identical
// cameras side by side, so rectification keeps fx and the baseline.
class RawSequenceTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = vo::testing::MakeTempDir("raw_sequence");
    fs::create_directories(dir_ + "/image_0");
    fs::create_directories(dir_ + "/image_1");
    cv::RNG rng(5);
    for (int i = 0; i < 3; ++i) {
      cv::Mat image(kHeight, kWidth, CV_8UC1);
      rng.fill(image, cv::RNG::UNIFORM, 0, 255);
      char name[16];
      std::snprintf(name, sizeof(name), "%06d.png", i);
      ASSERT_TRUE(cv::imwrite(dir_ + "/image_0/" + name, image));
      ASSERT_TRUE(cv::imwrite(dir_ + "/image_1/" + name, image));
    }
    std::ofstream(dir_ + "/times.txt") << "0.0\n0.1\n0.2\n";
    calib_path_ = dir_ + "/stereo.yaml";
    cv::FileStorage fs(calib_path_, cv::FileStorage::WRITE);
    const cv::Matx33d k(500, 0, 320, 0, 500, 240, 0, 0, 1);
    fs << "image_width" << kWidth << "image_height" << kHeight;
    fs << "K1" << cv::Mat(k) << "D1" << cv::Mat::zeros(1, 5, CV_64F);
    fs << "K2" << cv::Mat(k) << "D2" << cv::Mat::zeros(1, 5, CV_64F);
    fs << "R" << cv::Mat(cv::Matx33d::eye());
    // OpenCV convention: x_right = R x_left + T, so a right camera 0.5 m to
    // the right has T = (-0.5, 0, 0).
    fs << "T" << cv::Mat(cv::Vec3d(-0.5, 0, 0));
    fs.release();
  }

  SequenceInputOptions Options() const {
    SequenceInputOptions options;
    options.dir = dir_;
    options.calib_path = calib_path_;
    return options;
  }

  static constexpr int kWidth = 640;
  static constexpr int kHeight = 480;
  std::string dir_;
  std::string calib_path_;
};

TEST_F(RawSequenceTest, RectifiesWithTheYamlCalibration) {
  absl::StatusOr<SequenceInput> input = SequenceInput::Open(Options());
  ASSERT_TRUE(input.ok()) << input.status();
  EXPECT_EQ(input->num_frames(), 3);
  ASSERT_TRUE(input->raw_calibration().has_value());
  EXPECT_NEAR(input->rig().baseline_m, 0.5, 1e-9);
  EXPECT_EQ(input->rig().image_size, cv::Size(kWidth, kHeight));
  EXPECT_FALSE(input->ground_truth_path().has_value());
  EXPECT_EQ(input->timestamps_ns()[2], 200000000);
  absl::StatusOr<StereoFrame> frame = input->LoadFrame(1);
  ASSERT_TRUE(frame.ok()) << frame.status();
  EXPECT_EQ(frame->left.size(), cv::Size(kWidth, kHeight));
  EXPECT_EQ(frame->right.type(), CV_8UC1);
  EXPECT_EQ(frame->timestamp_ns, 100000000);
  EXPECT_EQ(input->LoadFrame(3).status().code(), absl::StatusCode::kOutOfRange);
}

TEST_F(RawSequenceTest, MissingRightImageIsNotFoundNamingIt) {
  fs::remove(dir_ + "/image_1/000002.png");
  absl::StatusOr<SequenceInput> input = SequenceInput::Open(Options());
  ASSERT_FALSE(input.ok());
  EXPECT_EQ(input.status().code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(input.status().message(), HasSubstr("image_1/000002.png"));
}

TEST_F(RawSequenceTest, WrongImageSizeNamesTheFile) {
  ASSERT_TRUE(cv::imwrite(dir_ + "/image_0/000001.png", cv::Mat(100, 200, CV_8UC1, cv::Scalar(7))));
  absl::StatusOr<SequenceInput> input = SequenceInput::Open(Options());
  ASSERT_TRUE(input.ok()) << input.status();
  absl::StatusOr<StereoFrame> frame = input->LoadFrame(1);
  ASSERT_FALSE(frame.ok());
  EXPECT_EQ(frame.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(frame.status().message(), HasSubstr("image_0/000001.png' is 200x100"));
}

TEST_F(RawSequenceTest, CorruptImageNamesTheFile) {
  std::ofstream(dir_ + "/image_1/000000.png", std::ios::binary) << "not a png";
  absl::StatusOr<SequenceInput> input = SequenceInput::Open(Options());
  ASSERT_TRUE(input.ok()) << input.status();
  absl::StatusOr<StereoFrame> frame = input->LoadFrame(0);
  ASSERT_FALSE(frame.ok());
  EXPECT_EQ(frame.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(frame.status().message(), HasSubstr("image_1/000000.png"));
}

TEST_F(RawSequenceTest, MissingCalibrationIsNotFound) {
  SequenceInputOptions options = Options();
  options.calib_path = dir_ + "/none.yaml";
  absl::StatusOr<SequenceInput> input = SequenceInput::Open(options);
  ASSERT_FALSE(input.ok());
  EXPECT_EQ(input.status().code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(input.status().message(), HasSubstr("none.yaml"));
}

}  // namespace
}  // namespace vo::client
