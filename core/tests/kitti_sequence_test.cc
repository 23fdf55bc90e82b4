#include "vo/core/kitti_sequence.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <optional>
#include <string>
#include <vector>

#include "absl/strings/str_format.h"
#include "test_support.h"

namespace vo {
namespace {

namespace fs = std::filesystem;
using ::testing::EndsWith;
using ::testing::HasSubstr;
using ::testing::Not;

constexpr char kGrayCalib[] =
    "P0: 500 0 160 0 0 500 60 0 0 0 1 0\n"
    "P1: 500 0 160 -250 0 500 60 0 0 0 1 0\n";
constexpr char kColorCalib[] =
    "P0: 500 0 160 0 0 500 60 0 0 0 1 0\n"
    "P1: 500 0 160 -250 0 500 60 0 0 0 1 0\n"
    "P2: 500 0 160 30 0 500 60 0 0 0 1 0\n"
    "P3: 500 0 160 -220 0 500 60 0 0 0 1 0\n";
const cv::Size kSize(320, 120);

void WriteText(const std::string& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary);
  out << text;
}

// A textured test image whose content depends on `seed`.
cv::Mat TestImage(const cv::Size& size, int seed, int type = CV_8UC1) {
  cv::Mat image(size, type);
  cv::RNG rng(seed);
  rng.fill(image, cv::RNG::UNIFORM, 0, 256);
  return image;
}

// Writes a small KITTI-layout sequence of `num_frames` frames into `dir`.
void MakeSequence(const std::string& dir, int num_frames, CameraPair camera = CameraPair::kGray) {
  const bool gray = camera == CameraPair::kGray;
  const std::string left = dir + (gray ? "/image_0" : "/image_2");
  const std::string right = dir + (gray ? "/image_1" : "/image_3");
  fs::create_directories(left);
  fs::create_directories(right);
  std::string times;
  for (int i = 0; i < num_frames; ++i) {
    const int type = gray ? CV_8UC1 : CV_8UC3;
    const std::string name = absl::StrFormat("/%06d.png", i);
    ASSERT_TRUE(cv::imwrite(left + name, TestImage(kSize, 2 * i, type)));
    ASSERT_TRUE(cv::imwrite(right + name, TestImage(kSize, 2 * i + 1, type)));
    times += absl::StrFormat("%e\n", 0.1 * i);
  }
  WriteText(dir + "/calib.txt", gray ? kGrayCalib : kColorCalib);
  WriteText(dir + "/times.txt", times);
}

TEST(KittiSequence, OpensTheSharedClip) {
  const std::optional<std::string> dir = testing::SharedDataDir("kitti_seq00_0000-0099");
  if (!dir) {
    GTEST_SKIP() << "../shared/data/kitti_seq00_0000-0099 not found: skipping "
                    "the real KITTI clip";
  }
  const absl::StatusOr<KittiSequence> sequence = KittiSequence::Open(*dir);
  ASSERT_TRUE(sequence.ok()) << sequence.status();
  EXPECT_EQ(sequence->num_frames(), 100);
  EXPECT_EQ(sequence->rig().image_size, cv::Size(1241, 376));
  EXPECT_DOUBLE_EQ(sequence->rig().fx, 718.856);
  EXPECT_DOUBLE_EQ(sequence->rig().baseline_m, 386.1448 / 718.856);
  // times.txt: 0.000000e+00, 1.037359e-01, 2.073381e-01, ...
  ASSERT_EQ(sequence->timestamps_ns().size(), 100u);
  EXPECT_EQ(sequence->timestamps_ns()[0], 0);
  EXPECT_EQ(sequence->timestamps_ns()[1], 103735900);
  EXPECT_EQ(sequence->timestamps_ns()[2], 207338100);
  ASSERT_TRUE(sequence->ground_truth_path().has_value());
  EXPECT_THAT(*sequence->ground_truth_path(), EndsWith("poses.txt"));
  EXPECT_THAT(sequence->LeftImagePath(7), EndsWith("image_0/000007.png"));
  EXPECT_THAT(sequence->RightImagePath(99), EndsWith("image_1/000099.png"));

  const absl::StatusOr<StereoFrame> frame = sequence->LoadFrame(99);
  ASSERT_TRUE(frame.ok()) << frame.status();
  EXPECT_EQ(frame->timestamp_ns, sequence->timestamps_ns()[99]);
  EXPECT_EQ(frame->left.type(), CV_8UC1);
  EXPECT_EQ(frame->left.size(), cv::Size(1241, 376));
  EXPECT_EQ(frame->right.size(), cv::Size(1241, 376));
  EXPECT_EQ(sequence->LoadFrame(100).status().code(), absl::StatusCode::kOutOfRange);
}

TEST(KittiSequence, OpensAndLoadsASyntheticSequence) {
  const std::string dir = testing::MakeTempDir("kitti");
  MakeSequence(dir, 3);
  const absl::StatusOr<KittiSequence> sequence = KittiSequence::Open(dir);
  ASSERT_TRUE(sequence.ok()) << sequence.status();
  EXPECT_EQ(sequence->num_frames(), 3);
  EXPECT_EQ(sequence->rig().image_size, kSize);
  EXPECT_DOUBLE_EQ(sequence->rig().baseline_m, 0.5);
  EXPECT_EQ(sequence->timestamps_ns(), (std::vector<int64_t>{0, 100000000, 200000000}));
  EXPECT_FALSE(sequence->ground_truth_path().has_value());

  const absl::StatusOr<StereoFrame> frame = sequence->LoadFrame(2);
  ASSERT_TRUE(frame.ok()) << frame.status();
  EXPECT_EQ(frame->timestamp_ns, 200000000);
  // PNG is lossless: the pixels come back exactly.
  EXPECT_EQ(cv::norm(frame->left, TestImage(kSize, 4), cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::norm(frame->right, TestImage(kSize, 5), cv::NORM_INF), 0.0);
  EXPECT_EQ(sequence->LoadFrame(-1).status().code(), absl::StatusCode::kOutOfRange);
}

TEST(KittiSequence, TimestampsAreRoundedToNanoseconds) {
  const std::string dir = testing::MakeTempDir("kitti");
  MakeSequence(dir, 3);
  WriteText(dir + "/times.txt", "0.0000000004\n0.1037359\r\n1.0000000006\n\n");
  const absl::StatusOr<KittiSequence> sequence = KittiSequence::Open(dir);
  ASSERT_TRUE(sequence.ok()) << sequence.status();
  EXPECT_EQ(sequence->timestamps_ns(), (std::vector<int64_t>{0, 103735900, 1000000001}));
}

TEST(KittiSequence, ColorPairIsReadAsGray) {
  const std::string dir = testing::MakeTempDir("kitti");
  MakeSequence(dir, 2, CameraPair::kColor);
  // A colour-only download opened as grey says which pair it has.
  const absl::Status gray = KittiSequence::Open(dir, CameraPair::kGray).status();
  EXPECT_EQ(gray.code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(std::string(gray.message()), HasSubstr("image_0' not found"));
  EXPECT_THAT(std::string(gray.message()), HasSubstr("colour pair image_2/image_3"));
  EXPECT_THAT(std::string(gray.message()), HasSubstr("--camera=color"));
  const absl::StatusOr<KittiSequence> sequence = KittiSequence::Open(dir, CameraPair::kColor);
  ASSERT_TRUE(sequence.ok()) << sequence.status();
  // (30 - -220) / 500 from P2 / P3.
  EXPECT_DOUBLE_EQ(sequence->rig().baseline_m, 0.5);
  EXPECT_THAT(sequence->LeftImagePath(1), EndsWith("image_2/000001.png"));
  const absl::StatusOr<StereoFrame> frame = sequence->LoadFrame(1);
  ASSERT_TRUE(frame.ok()) << frame.status();
  ASSERT_EQ(frame->left.type(), CV_8UC1);
  cv::Mat expected;
  cv::cvtColor(TestImage(kSize, 2, CV_8UC3), expected, cv::COLOR_BGR2GRAY);
  // The PNG codec's grey conversion may round differently from cvtColor.
  EXPECT_LE(cv::norm(frame->left, expected, cv::NORM_INF), 1.0);
}

TEST(KittiSequence, MissingFrameFileIsNotFound) {
  const std::string dir = testing::MakeTempDir("kitti");
  MakeSequence(dir, 4);
  const std::string missing = dir + "/image_1/000002.png";
  fs::remove(missing);
  const absl::StatusOr<KittiSequence> sequence = KittiSequence::Open(dir);
  EXPECT_EQ(sequence.status().code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(std::string(sequence.status().message()), HasSubstr(missing));
  EXPECT_THAT(std::string(sequence.status().message()), HasSubstr("frame 2"));
}

TEST(KittiSequence, MissingFilesAndFoldersAreNotFound) {
  const std::string dir = testing::MakeTempDir("kitti");
  EXPECT_EQ(KittiSequence::Open(dir + "/nope").status().code(), absl::StatusCode::kNotFound);
  // An empty folder has neither pair to suggest.
  const absl::Status empty = KittiSequence::Open(dir).status();
  EXPECT_EQ(empty.code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(std::string(empty.message()), HasSubstr("image_0' not found"));
  EXPECT_THAT(std::string(empty.message()), Not(HasSubstr("pair")));
  MakeSequence(dir, 2);
  const absl::Status color = KittiSequence::Open(dir, CameraPair::kColor).status();
  EXPECT_EQ(color.code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(std::string(color.message()), HasSubstr("grey pair image_0/image_1"));
  fs::remove(dir + "/calib.txt");
  absl::StatusOr<KittiSequence> sequence = KittiSequence::Open(dir);
  EXPECT_EQ(sequence.status().code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(std::string(sequence.status().message()), HasSubstr("calib.txt"));
  fs::remove(dir + "/times.txt");
  sequence = KittiSequence::Open(dir);
  EXPECT_EQ(sequence.status().code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(std::string(sequence.status().message()), HasSubstr("times.txt"));
}

TEST(KittiSequence, CorruptPngIsInvalidArgumentNamingTheFile) {
  const std::string dir = testing::MakeTempDir("kitti");
  MakeSequence(dir, 3);
  const std::string corrupt = dir + "/image_0/000001.png";
  WriteText(corrupt, "\x89PNG\r\n\x1a\n this is not really a PNG");
  // Open only checks that files exist.
  const absl::StatusOr<KittiSequence> sequence = KittiSequence::Open(dir);
  ASSERT_TRUE(sequence.ok()) << sequence.status();
  const absl::StatusOr<StereoFrame> frame = sequence->LoadFrame(1);
  EXPECT_EQ(frame.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(frame.status().message()), HasSubstr(corrupt));
  EXPECT_TRUE(sequence->LoadFrame(2).ok());

  // The first left image sets the rig size, so Open itself decodes it.
  const std::string first = dir + "/image_0/000000.png";
  WriteText(first, "garbage");
  const absl::StatusOr<KittiSequence> reopened = KittiSequence::Open(dir);
  EXPECT_EQ(reopened.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(reopened.status().message()), HasSubstr(first));
}

TEST(KittiSequence, SizeMismatchIsInvalidArgument) {
  const std::string dir = testing::MakeTempDir("kitti");
  MakeSequence(dir, 3);
  const std::string right = dir + "/image_1/000001.png";
  ASSERT_TRUE(cv::imwrite(right, TestImage(cv::Size(300, 120), 9)));
  const std::string left = dir + "/image_0/000002.png";
  ASSERT_TRUE(cv::imwrite(left, TestImage(cv::Size(320, 100), 9)));
  const absl::StatusOr<KittiSequence> sequence = KittiSequence::Open(dir);
  ASSERT_TRUE(sequence.ok()) << sequence.status();

  const absl::StatusOr<StereoFrame> frame1 = sequence->LoadFrame(1);
  EXPECT_EQ(frame1.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(frame1.status().message()),
              HasSubstr("right image '" + right + "' is 300x120, but the left image is 320x120"));

  const absl::StatusOr<StereoFrame> frame2 = sequence->LoadFrame(2);
  EXPECT_EQ(frame2.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(frame2.status().message()),
              HasSubstr("left image '" + left + "' is 320x100, calibration expects 320x120"));
}

TEST(KittiSequence, BadTimesTxtNamesTheLine) {
  const std::string dir = testing::MakeTempDir("kitti");
  MakeSequence(dir, 3);
  WriteText(dir + "/times.txt", "0.0\n0.1\nabc\n");
  absl::StatusOr<KittiSequence> sequence = KittiSequence::Open(dir);
  EXPECT_EQ(sequence.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(sequence.status().message()), HasSubstr("times.txt' line 3: 'abc'"));

  WriteText(dir + "/times.txt", "0.0\n0.2\n0.1\n");
  sequence = KittiSequence::Open(dir);
  EXPECT_EQ(sequence.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(sequence.status().message()), HasSubstr("line 3"));
  EXPECT_THAT(std::string(sequence.status().message()), HasSubstr("does not increase"));

  WriteText(dir + "/times.txt", "0.0\n\n0.2\n");
  EXPECT_EQ(KittiSequence::Open(dir).status().code(), absl::StatusCode::kInvalidArgument);
  WriteText(dir + "/times.txt", "\n");
  EXPECT_THAT(std::string(KittiSequence::Open(dir).status().message()), HasSubstr("no timestamps"));
  // More timestamps than images: frame 3 is missing.
  WriteText(dir + "/times.txt", "0\n0.1\n0.2\n0.3\n");
  sequence = KittiSequence::Open(dir);
  EXPECT_EQ(sequence.status().code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(std::string(sequence.status().message()), HasSubstr("000003.png"));
}

TEST(KittiSequence, BadCalibrationNamesTheFile) {
  const std::string dir = testing::MakeTempDir("kitti");
  MakeSequence(dir, 2);
  WriteText(dir + "/calib.txt", "P0: 500 0 160 0 0 500 60 0 0 0 1 0\n");
  const absl::StatusOr<KittiSequence> sequence = KittiSequence::Open(dir);
  EXPECT_EQ(sequence.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(sequence.status().message()), HasSubstr("calib.txt"));
  EXPECT_THAT(std::string(sequence.status().message()), HasSubstr("no 'P1:' row"));
}

TEST(KittiSequence, FindsGroundTruthBesideOrInKittiLayout) {
  const std::string root = testing::MakeTempDir("kitti");
  const std::string dir = root + "/dataset/sequences/07";
  MakeSequence(dir, 2);
  const std::string kitti_gt = root + "/dataset/poses/07.txt";
  fs::create_directories(root + "/dataset/poses");
  WriteText(kitti_gt, "1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 1 1\n");

  for (const std::string& spelling : {dir, dir + "/", dir + "/../07"}) {
    const absl::StatusOr<KittiSequence> sequence = KittiSequence::Open(spelling);
    ASSERT_TRUE(sequence.ok()) << sequence.status();
    ASSERT_TRUE(sequence->ground_truth_path().has_value()) << spelling;
    EXPECT_EQ(fs::canonical(*sequence->ground_truth_path()), fs::canonical(kitti_gt)) << spelling;
  }

  // A poses.txt beside the images wins.
  WriteText(dir + "/poses.txt", "1 0 0 0 0 1 0 0 0 0 1 0\n");
  const absl::StatusOr<KittiSequence> sequence = KittiSequence::Open(dir);
  ASSERT_TRUE(sequence.ok()) << sequence.status();
  ASSERT_TRUE(sequence->ground_truth_path().has_value());
  EXPECT_EQ(fs::canonical(*sequence->ground_truth_path()), fs::canonical(dir + "/poses.txt"));
}

TEST(ReadFileToString, ReadsBytesAndReportsMissingFiles) {
  const std::string dir = testing::MakeTempDir("read");
  const std::string path = dir + "/bytes.bin";
  const std::string bytes("a\0b\r\nc", 6);
  WriteText(path, bytes);
  const absl::StatusOr<std::string> read = ReadFileToString(path);
  ASSERT_TRUE(read.ok()) << read.status();
  EXPECT_EQ(*read, bytes);

  const absl::StatusOr<std::string> missing = ReadFileToString(dir + "/absent");
  EXPECT_EQ(missing.status().code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(std::string(missing.status().message()), HasSubstr(dir + "/absent"));
  EXPECT_EQ(ReadFileToString(dir).status().code(), absl::StatusCode::kNotFound);
}

TEST(DecodeGrayImage, DecodesGrayAndColorAndRejectsGarbage) {
  std::vector<uint8_t> png;
  ASSERT_TRUE(cv::imencode(".png", TestImage(kSize, 3), png));
  absl::StatusOr<cv::Mat> image = DecodeGrayImage(std::string(png.begin(), png.end()), "gray.png");
  ASSERT_TRUE(image.ok()) << image.status();
  EXPECT_EQ(image->type(), CV_8UC1);
  EXPECT_EQ(cv::norm(*image, TestImage(kSize, 3), cv::NORM_INF), 0.0);

  ASSERT_TRUE(cv::imencode(".png", cv::Mat(kSize, CV_8UC3, cv::Scalar(10, 20, 30)), png));
  image = DecodeGrayImage(std::string(png.begin(), png.end()), "color.png");
  ASSERT_TRUE(image.ok()) << image.status();
  EXPECT_EQ(image->type(), CV_8UC1);
  EXPECT_EQ(image->size(), kSize);

  // Truncated PNG: a valid header but the data cut short.
  const std::string truncated(png.begin(), png.begin() + png.size() / 2);
  for (const std::string& bytes : {std::string("not an image"), std::string(), truncated}) {
    image = DecodeGrayImage(bytes, "camera 0 frame 12");
    EXPECT_EQ(image.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_THAT(std::string(image.status().message()), HasSubstr("camera 0 frame 12"));
  }
}

// Only PNG and JPEG reach OpenCV's decoders: a DICOM-looking buffer made
// Debian's GDCM abort the process (fuzz_image_decode; the input is
// tests/fuzz/corpus/fuzz_image_decode/regress_gdcm_assert_dicom.bin), and the
// other formats imdecode would try are no part of the contract either.
TEST(DecodeGrayImage, RefusesEveryFormatButPngAndJpegBeforeDecoding) {
  const std::string dicom = std::string(16, '\xff') + std::string(110, '!') + "\xff\xff" + "DICM";
  std::vector<uint8_t> bmp, jpeg;
  ASSERT_TRUE(cv::imencode(".bmp", TestImage(kSize, 4), bmp));
  ASSERT_TRUE(cv::imencode(".jpg", TestImage(kSize, 4), jpeg));
  for (const std::string& bytes :
       {dicom, std::string(bmp.begin(), bmp.end()), std::string("\xff\xd8")}) {
    const absl::StatusOr<cv::Mat> image = DecodeGrayImage(bytes, "frame 7");
    EXPECT_EQ(image.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_THAT(std::string(image.status().message()),
                HasSubstr("image 'frame 7' is not a PNG or JPEG file"));
  }
  const absl::StatusOr<cv::Mat> decoded =
      DecodeGrayImage(std::string(jpeg.begin(), jpeg.end()), "frame 8");
  ASSERT_TRUE(decoded.ok()) << decoded.status();
  EXPECT_EQ(decoded->size(), kSize);
}

}  // namespace
}  // namespace vo
