#include "proto_conversion.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>
#include <string>
#include <vector>

namespace vo::server {
namespace {

namespace v1 = ::vo::v1;
using ::testing::HasSubstr;

std::string Encode(const cv::Mat& image, const char* ext) {
  std::vector<uchar> bytes;
  EXPECT_TRUE(cv::imencode(ext, image, bytes));
  return std::string(bytes.begin(), bytes.end());
}

cv::Mat Gradient(cv::Size size) {
  cv::Mat m(size, CV_8UC1);
  for (int y = 0; y < size.height; ++y) {
    for (int x = 0; x < size.width; ++x) m.at<uchar>(y, x) = static_cast<uchar>((x + 3 * y) & 255);
  }
  return m;
}

TEST(PeekEncodedImageSize, ReadsPngAndJpegHeaders) {
  const cv::Mat image = Gradient(cv::Size(123, 45));
  absl::StatusOr<cv::Size> png =
      PeekEncodedImageSize(Encode(image, ".png"), v1::IMAGE_ENCODING_PNG);
  ASSERT_TRUE(png.ok()) << png.status();
  EXPECT_EQ(*png, cv::Size(123, 45));
  absl::StatusOr<cv::Size> jpeg =
      PeekEncodedImageSize(Encode(image, ".jpg"), v1::IMAGE_ENCODING_JPEG);
  ASSERT_TRUE(jpeg.ok()) << jpeg.status();
  EXPECT_EQ(*jpeg, cv::Size(123, 45));
  EXPECT_EQ(
      PeekEncodedImageSize("not a png at all, really", v1::IMAGE_ENCODING_PNG).status().code(),
      absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(
      PeekEncodedImageSize(std::string("\xff\xd8\xff", 3), v1::IMAGE_ENCODING_JPEG).status().code(),
      absl::StatusCode::kInvalidArgument);
}

TEST(PrecheckFrame, RefusesAPngBombBeforeDecoding) {
  // A PNG header claiming 60000 x 60000 pixels; the data behind it is junk.
  std::string png = Encode(Gradient(cv::Size(8, 8)), ".png");
  const unsigned char big[8] = {0, 0, 0xea, 0x60, 0, 0, 0xea, 0x60};
  png.replace(16, 8, reinterpret_cast<const char*>(big), 8);
  v1::Frame frame;
  frame.mutable_left()->set_encoding(v1::IMAGE_ENCODING_PNG);
  frame.mutable_left()->set_data(png);
  *frame.mutable_right() = frame.left();
  const absl::Status s = PrecheckFrame(frame, cv::Size(640, 480));
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(s.message(), "left image is 60000x60000, calibration expects 640x480");
}

TEST(PrecheckFrame, RefusesMislabelledAndMisdeclaredImagesNamingTheProblem) {
  const cv::Size size(64, 48);
  const std::string png = Encode(Gradient(size), ".png");
  const std::string jpeg = Encode(Gradient(size), ".jpg");
  v1::Frame good;
  good.mutable_left()->set_encoding(v1::IMAGE_ENCODING_PNG);
  good.mutable_left()->set_data(png);
  *good.mutable_right() = good.left();
  ASSERT_TRUE(PrecheckFrame(good, size).ok());

  auto message = [&](const v1::Frame& frame) {
    const absl::Status s = PrecheckFrame(frame, size);
    EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
    return std::string(s.message());
  };
  v1::Frame jpeg_as_png = good;
  jpeg_as_png.mutable_right()->set_data(jpeg);
  EXPECT_EQ(message(jpeg_as_png), "right image: not a PNG file (bad signature or IHDR)");
  v1::Frame png_as_jpeg = good;
  png_as_jpeg.mutable_left()->set_encoding(v1::IMAGE_ENCODING_JPEG);
  EXPECT_EQ(message(png_as_jpeg), "left image: not a JPEG file (no SOI marker)");
  v1::Frame unset = good;
  unset.mutable_left()->clear_encoding();
  EXPECT_EQ(message(unset), "left image has no encoding (expected GRAY8, PNG or JPEG)");
  v1::Frame unknown = good;
  unknown.mutable_left()->set_encoding(static_cast<v1::ImageEncoding>(42));
  EXPECT_EQ(message(unknown), "left image has unknown encoding 42");

  // A declared size that disagrees with the calibration, and a file whose
  // header disagrees with it (nothing declared).
  v1::Frame declared = good;
  declared.mutable_left()->set_width(32);
  declared.mutable_left()->set_height(24);
  EXPECT_EQ(message(declared), "left image is 32x24, calibration expects 64x48");
  v1::Frame other_file = good;
  other_file.mutable_right()->set_data(Encode(Gradient(cv::Size(32, 24)), ".png"));
  EXPECT_EQ(message(other_file), "right image is 32x24, calibration expects 64x48");

  v1::Frame disparity = good;
  disparity.mutable_disparity()->set_width(32);
  disparity.mutable_disparity()->set_height(24);
  disparity.mutable_disparity()->mutable_data()->resize(32 * 24 * 4);
  EXPECT_EQ(message(disparity), "disparity map is 32x24, calibration expects 64x48");
  disparity.mutable_disparity()->set_width(64);
  disparity.mutable_disparity()->set_height(48);
  EXPECT_EQ(message(disparity), "disparity map has 3072 bytes, expected 12288 (float32 per pixel)");
}

TEST(DecodeFrame, DecodesEveryEncodingToTheSamePixels) {
  const cv::Size size(64, 48);
  const cv::Mat left = Gradient(size);
  const cv::Mat right = 255 - left;
  v1::Frame frame;
  frame.set_timestamp_ns(77);
  frame.mutable_left()->set_encoding(v1::IMAGE_ENCODING_GRAY8);
  frame.mutable_left()->set_width(64);
  frame.mutable_left()->set_height(48);
  frame.mutable_left()->set_data(std::string(reinterpret_cast<const char*>(left.data), 64 * 48));
  frame.mutable_right()->set_encoding(v1::IMAGE_ENCODING_PNG);
  frame.mutable_right()->set_data(Encode(right, ".png"));
  cv::Mat disparity(size, CV_32FC1, cv::Scalar(7.5f));
  frame.mutable_disparity()->set_width(64);
  frame.mutable_disparity()->set_height(48);
  frame.mutable_disparity()->set_data(
      std::string(reinterpret_cast<const char*>(disparity.data), 64 * 48 * 4));

  absl::StatusOr<StereoFrame> decoded = DecodeFrame(frame, size);
  ASSERT_TRUE(decoded.ok()) << decoded.status();
  EXPECT_EQ(decoded->timestamp_ns, 77);
  EXPECT_EQ(cv::norm(decoded->left, left, cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::norm(decoded->right, right, cv::NORM_INF), 0.0);
  ASSERT_EQ(decoded->disparity.type(), CV_32FC1);
  EXPECT_FLOAT_EQ(decoded->disparity.at<float>(10, 10), 7.5f);

  frame.mutable_disparity()->mutable_data()->resize(100);
  EXPECT_THAT(DecodeFrame(frame, size).status().message(),
              HasSubstr("disparity map has 100 bytes, expected 12288"));
  frame.clear_disparity();
  frame.clear_right();
  EXPECT_THAT(DecodeFrame(frame, size).status().message(), HasSubstr("lacks the right image"));
}

}  // namespace
}  // namespace vo::server
