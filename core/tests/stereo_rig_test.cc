#include "vo/core/stereo_rig.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <vector>

#include "absl/strings/str_replace.h"
#include "test_support.h"

namespace vo {
namespace {

using ::testing::HasSubstr;

// The contents of ../shared/data/kitti_seq00_0000-0099/calib.txt (KITTI
// sequences 00-02), embedded so the test runs without the shared data.
constexpr char kKitti00Calib[] =
    "P0: 7.188560000000e+02 0.000000000000e+00 6.071928000000e+02 "
    "0.000000000000e+00 0.000000000000e+00 7.188560000000e+02 "
    "1.852157000000e+02 0.000000000000e+00 0.000000000000e+00 "
    "0.000000000000e+00 1.000000000000e+00 0.000000000000e+00\n"
    "P1: 7.188560000000e+02 0.000000000000e+00 6.071928000000e+02 "
    "-3.861448000000e+02 0.000000000000e+00 7.188560000000e+02 "
    "1.852157000000e+02 0.000000000000e+00 0.000000000000e+00 "
    "0.000000000000e+00 1.000000000000e+00 0.000000000000e+00\n";

const cv::Size kKittiSize(1241, 376);

StereoRig ValidRig() {
  StereoRig rig;
  rig.fx = 718.856;
  rig.fy = 718.856;
  rig.cx = 607.1928;
  rig.cy = 185.2157;
  rig.baseline_m = 0.54;
  rig.image_size = kKittiSize;
  return rig;
}

TEST(StereoRig, ValidRigPasses) { EXPECT_TRUE(ValidRig().Validate().ok()); }

TEST(StereoRig, RejectsBadFields) {
  struct Case {
    void (*mutate)(StereoRig*);
    const char* expected;
  };
  const Case cases[] = {
      {[](StereoRig* r) { r->fx = std::numeric_limits<double>::quiet_NaN(); }, "fx is not finite"},
      {[](StereoRig* r) { r->cy = std::numeric_limits<double>::infinity(); }, "cy is not finite"},
      {[](StereoRig* r) { r->fx = 0.0; }, "fx must be > 0"},
      {[](StereoRig* r) { r->fy = -1.0; }, "fy must be > 0"},
      {[](StereoRig* r) { r->baseline_m = 0.0; }, "baseline_m must be > 0"},
      {[](StereoRig* r) { r->baseline_m = -0.5; }, "baseline_m must be > 0"},
      {[](StereoRig* r) { r->image_size = cv::Size(); }, "image_size"},
      // 1241 * 1.5 = 1861.5: just beyond the allowed slack.
      {[](StereoRig* r) { r->cx = 1862.0; }, "cx=1862"},
      {[](StereoRig* r) { r->cy = -189.0; }, "cy=-189"},
  };
  for (const Case& c : cases) {
    StereoRig rig = ValidRig();
    c.mutate(&rig);
    const absl::Status status = rig.Validate();
    EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument) << c.expected;
    EXPECT_THAT(std::string(status.message()), HasSubstr(c.expected));
  }
  // The principal point may lie off-centre (rectification moves it), within
  // half an image of the border.
  StereoRig rig = ValidRig();
  rig.cx = 1800.0;
  rig.cy = -150.0;
  EXPECT_TRUE(rig.Validate().ok());
}

TEST(ParseKittiCalibration, GrayPairOfSequence00) {
  const absl::StatusOr<StereoRig> rig =
      ParseKittiCalibration(kKitti00Calib, CameraPair::kGray, kKittiSize);
  ASSERT_TRUE(rig.ok()) << rig.status();
  EXPECT_DOUBLE_EQ(rig->fx, 718.856);
  EXPECT_DOUBLE_EQ(rig->fy, 718.856);
  EXPECT_DOUBLE_EQ(rig->cx, 607.1928);
  EXPECT_DOUBLE_EQ(rig->cy, 185.2157);
  EXPECT_DOUBLE_EQ(rig->baseline_m, 386.1448 / 718.856);
  EXPECT_NEAR(rig->baseline_m, 0.5371657, 1e-7);
  EXPECT_EQ(rig->image_size, kKittiSize);
}

TEST(ParseKittiCalibration, MatchesSharedCalibFileWhenPresent) {
  const std::optional<std::string> dir = testing::SharedDataDir("kitti_seq00_0000-0099");
  if (!dir) {
    GTEST_SKIP() << "../shared/data/kitti_seq00_0000-0099 not found: skipping "
                    "the check against the real calib.txt";
  }
  const absl::StatusOr<StereoRig> from_file =
      LoadKittiCalibration(*dir + "/calib.txt", CameraPair::kGray, kKittiSize);
  ASSERT_TRUE(from_file.ok()) << from_file.status();
  EXPECT_DOUBLE_EQ(from_file->fx, 718.856);
  EXPECT_DOUBLE_EQ(from_file->baseline_m, 386.1448 / 718.856);
}

// A full KITTI odometry calib.txt has four cameras and the velodyne
// extrinsics; the rows we do not use must not get in the way.
std::string FullCalibText() {
  return std::string(kKitti00Calib) +
         "P2: 7.188560000000e+02 0.000000000000e+00 6.071928000000e+02 "
         "4.538225000000e+01 0.000000000000e+00 7.188560000000e+02 "
         "1.852157000000e+02 -1.130887000000e-01 0.000000000000e+00 "
         "0.000000000000e+00 1.000000000000e+00 3.779761000000e-03\n"
         "P3: 7.188560000000e+02 0.000000000000e+00 6.071928000000e+02 "
         "-3.372877000000e+02 0.000000000000e+00 7.188560000000e+02 "
         "1.852157000000e+02 2.369057000000e+00 0.000000000000e+00 "
         "0.000000000000e+00 1.000000000000e+00 4.915215000000e-03\n"
         "R0_rect: 1 0 0 0 1 0 0 0 1\n"
         "Tr: 4.276802385584e-04 -9.999672484946e-01 -8.084491683471e-03 "
         "-1.198459927713e-02 -7.210626507497e-03 8.081198471645e-03 "
         "-9.999413164504e-01 -5.403984729748e-02 9.999738645903e-01 "
         "4.859485810390e-04 -7.206933692422e-03 -2.921968648686e-01\n"
         "calib_time: 09-Jan-2012 13:57:47\n";
}

TEST(ParseKittiCalibration, ColorPairUsesP2AndP3) {
  const absl::StatusOr<StereoRig> rig =
      ParseKittiCalibration(FullCalibText(), CameraPair::kColor, kKittiSize);
  ASSERT_TRUE(rig.ok()) << rig.status();
  EXPECT_DOUBLE_EQ(rig->fx, 718.856);
  EXPECT_DOUBLE_EQ(rig->cx, 607.1928);
  // (P2[3] - P3[3]) / fx = (45.38225 + 337.2877) / 718.856.
  EXPECT_DOUBLE_EQ(rig->baseline_m, (45.38225 + 337.2877) / 718.856);
  EXPECT_NEAR(rig->baseline_m, 0.5323318, 1e-7);
}

TEST(ParseKittiCalibration, GrayPairIgnoresOtherRowsAndCrLf) {
  const std::string text = absl::StrReplaceAll(FullCalibText(), {{"\n", "\r\n"}});
  const absl::StatusOr<StereoRig> rig = ParseKittiCalibration(text, CameraPair::kGray, kKittiSize);
  ASSERT_TRUE(rig.ok()) << rig.status();
  EXPECT_DOUBLE_EQ(rig->baseline_m, 386.1448 / 718.856);
}

void ExpectInvalid(const std::string& text, CameraPair pair, const std::string& what) {
  const absl::StatusOr<StereoRig> rig = ParseKittiCalibration(text, pair, kKittiSize);
  ASSERT_FALSE(rig.ok()) << "expected an error containing '" << what << "'";
  EXPECT_EQ(rig.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(rig.status().message()), HasSubstr(what));
}

TEST(ParseKittiCalibration, RejectsBadInput) {
  const std::string calib = kKitti00Calib;
  // Missing P1 row.
  ExpectInvalid(calib.substr(0, calib.find("P1:")), CameraPair::kGray, "no 'P1:' row");
  // The colour rows are absent from this two-camera file.
  ExpectInvalid(calib, CameraPair::kColor, "no 'P2:' row");
  // Short row: drop the last number of P1.
  ExpectInvalid(absl::StrReplaceAll(
                    calib, {{"1.000000000000e+00 0.000000000000e+00\n", "1.000000000000e+00\n"}}),
                CameraPair::kGray, "has 11 numbers, expected 12");
  // NaN and garbage.
  ExpectInvalid(absl::StrReplaceAll(calib, {{"-3.861448000000e+02", "nan"}}), CameraPair::kGray,
                "'P1:' value 4 ('nan') is not finite");
  ExpectInvalid(absl::StrReplaceAll(calib, {{"-3.861448000000e+02", "abc"}}), CameraPair::kGray,
                "'P1:' value 4 ('abc') is not a number");
  // Zero and negative baselines (a swapped pair).
  ExpectInvalid(absl::StrReplaceAll(calib, {{"-3.861448000000e+02", "0"}}), CameraPair::kGray,
                "baseline_m must be > 0");
  ExpectInvalid(absl::StrReplaceAll(calib, {{"-3.861448000000e+02", "386.1448"}}),
                CameraPair::kGray, "baseline_m must be > 0, got -0.537");
  // fx of 0 would divide by zero.
  ExpectInvalid(absl::StrReplaceAll(calib, {{"P1: 7.188560000000e+02", "P1: 0"}}),
                CameraPair::kGray, "fx > 0");
  // No image size.
  const absl::StatusOr<StereoRig> no_size =
      ParseKittiCalibration(calib, CameraPair::kGray, cv::Size());
  EXPECT_EQ(no_size.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(no_size.status().message()), HasSubstr("image_size"));
}

TEST(LoadKittiCalibration, MissingFileIsNotFound) {
  const std::string dir = testing::MakeTempDir("calib");
  const absl::StatusOr<StereoRig> rig =
      LoadKittiCalibration(dir + "/calib.txt", CameraPair::kGray, kKittiSize);
  EXPECT_EQ(rig.status().code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(std::string(rig.status().message()), HasSubstr(dir + "/calib.txt"));
}

TEST(LoadKittiCalibration, ErrorNamesTheFile) {
  const std::string path = testing::MakeTempDir("calib") + "/calib.txt";
  std::ofstream(path) << "P0: 1 2 3\n";
  const absl::StatusOr<StereoRig> rig = LoadKittiCalibration(path, CameraPair::kGray, kKittiSize);
  EXPECT_EQ(rig.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(rig.status().message()), HasSubstr(path));
  EXPECT_THAT(std::string(rig.status().message()), HasSubstr("'P0:' has 3 numbers"));
}

// A raw stereo pair with distortion and a slightly rotated right camera.
RawStereoCalibration SyntheticRawCalibration() {
  RawStereoCalibration calib;
  calib.image_size = cv::Size(640, 480);
  calib.K1 = cv::Matx33d(700, 0, 318, 0, 702, 243, 0, 0, 1);
  calib.K2 = cv::Matx33d(690, 0, 325, 0, 689, 236, 0, 0, 1);
  calib.D1 = (cv::Mat_<double>(1, 5) << -0.12, 0.02, 0.001, -0.0008, 0.0);
  calib.D2 = (cv::Mat_<double>(1, 5) << -0.10, 0.015, -0.0005, 0.0007, 0.0);
  cv::Mat r;
  cv::Rodrigues(cv::Vec3d(0.010, -0.015, 0.006), r);
  calib.R = cv::Matx33d(r);
  calib.T = cv::Vec3d(-0.30, 0.004, -0.002);
  return calib;
}

TEST(RawStereoCalibration, Validate) {
  EXPECT_TRUE(SyntheticRawCalibration().Validate().ok());
  {
    RawStereoCalibration calib = SyntheticRawCalibration();
    calib.K1(0, 0) = std::numeric_limits<double>::quiet_NaN();
    EXPECT_THAT(std::string(calib.Validate().message()), HasSubstr("K1 has a non-finite"));
  }
  {
    RawStereoCalibration calib = SyntheticRawCalibration();
    calib.R(0, 0) = 2.0;
    EXPECT_THAT(std::string(calib.Validate().message()), HasSubstr("R is not a rotation"));
  }
  {
    RawStereoCalibration calib = SyntheticRawCalibration();
    calib.T = cv::Vec3d(0, 0, 0);
    EXPECT_THAT(std::string(calib.Validate().message()), HasSubstr("T must be non-zero"));
  }
  {
    RawStereoCalibration calib = SyntheticRawCalibration();
    calib.D2 = cv::Mat::zeros(1, 3, CV_64F);
    EXPECT_THAT(std::string(calib.Validate().message()), HasSubstr("D2 must be a vector"));
  }
  {
    RawStereoCalibration calib = SyntheticRawCalibration();
    calib.image_size = cv::Size(0, 480);
    EXPECT_EQ(calib.Validate().code(), absl::StatusCode::kInvalidArgument);
  }
}

void WriteYaml(const std::string& path, const RawStereoCalibration& calib, bool size_as_pair,
               bool with_t = true) {
  cv::FileStorage fs(path, cv::FileStorage::WRITE);
  fs << "K1" << cv::Mat(calib.K1) << "D1" << calib.D1;
  fs << "K2" << cv::Mat(calib.K2) << "D2" << calib.D2;
  fs << "R" << cv::Mat(calib.R);
  if (with_t) fs << "T" << cv::Mat(calib.T);
  if (size_as_pair) {
    fs << "image_size" << calib.image_size;
  } else {
    fs << "image_width" << calib.image_size.width << "image_height" << calib.image_size.height;
  }
}

TEST(LoadStereoCalibrationYaml, ReadsAllKeys) {
  const RawStereoCalibration expected = SyntheticRawCalibration();
  const std::string dir = testing::MakeTempDir("yaml");
  for (const bool size_as_pair : {false, true}) {
    const std::string path = dir + (size_as_pair ? "/pair.yaml" : "/wh.yaml");
    WriteYaml(path, expected, size_as_pair);
    const absl::StatusOr<RawStereoCalibration> calib = LoadStereoCalibrationYaml(path);
    ASSERT_TRUE(calib.ok()) << calib.status();
    EXPECT_EQ(calib->image_size, expected.image_size);
    EXPECT_LT(cv::norm(calib->K1 - expected.K1, cv::NORM_INF), 1e-12);
    EXPECT_LT(cv::norm(calib->K2 - expected.K2, cv::NORM_INF), 1e-12);
    EXPECT_LT(cv::norm(calib->R - expected.R, cv::NORM_INF), 1e-12);
    EXPECT_LT(cv::norm(calib->T - expected.T, cv::NORM_INF), 1e-12);
    EXPECT_LT(cv::norm(calib->D1, expected.D1, cv::NORM_INF), 1e-12);
    EXPECT_LT(cv::norm(calib->D2, expected.D2, cv::NORM_INF), 1e-12);
  }
}

TEST(LoadStereoCalibrationYaml, Errors) {
  const std::string dir = testing::MakeTempDir("yaml");
  EXPECT_EQ(LoadStereoCalibrationYaml(dir + "/absent.yaml").status().code(),
            absl::StatusCode::kNotFound);

  const std::string no_t = dir + "/no_t.yaml";
  WriteYaml(no_t, SyntheticRawCalibration(), false, /*with_t=*/false);
  const absl::StatusOr<RawStereoCalibration> missing = LoadStereoCalibrationYaml(no_t);
  EXPECT_EQ(missing.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(missing.status().message()), HasSubstr("no matrix 'T'"));

  const std::string garbage = dir + "/garbage.yaml";
  std::ofstream(garbage) << "%YAML:1.0\nK1: [unterminated\n";
  EXPECT_EQ(LoadStereoCalibrationYaml(garbage).status().code(), absl::StatusCode::kInvalidArgument);
}

// Inputs found by tests/fuzz/fuzz_stereo_yaml that used to end the process
// (an exception other than cv::Exception, an uncaught CV_Assert, or a
// multi-gigabyte allocation).
TEST(LoadStereoCalibrationYaml, HostileFilesAreInvalidArgument) {
  const std::string dir = testing::MakeTempDir("yaml_hostile");
  const std::string valid_rest =
      "D1: !!opencv-matrix\n   rows: 1\n   cols: 4\n   dt: d\n"
      "   data: [ 0., 0., 0., 0. ]\n"
      "K2: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
      "   data: [ 60., 0., 32., 0., 60., 24., 0., 0., 1. ]\n"
      "R: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
      "   data: [ 1., 0., 0., 0., 1., 0., 0., 0., 1. ]\n"
      "T: !!opencv-matrix\n   rows: 3\n   cols: 1\n   dt: d\n"
      "   data: [ -0.5, 0., 0. ]\n"
      "image_width: 64\nimage_height: 48\n";
  const struct {
    const char* name;
    std::string text;
    const char* message;
  } cases[] = {
      // An empty key at the end of the file: OpenCV's parser throws
      // std::length_error from inside FileStorage::open.
      {"empty_key", "%YAML:1.0\n   s: 5\n   :", "does not parse"},
      {"huge_rows",
       "%YAML:1.0\nK1: !!opencv-matrix\n   rows: 100000000\n   cols: 1000\n"
       "   dt: d\n   data: [ 1. ]\n" +
           valid_rest,
       "claims more than 16 entries"},
      // A 3-channel K1 passed every check and then failed the CV_Assert of
      // the cv::Matx33d conversion, outside any try.
      {"three_channel_k1",
       "%YAML:1.0\nK1: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: \"3d\"\n"
       "   data: [ 60., 0., 32., 0., 60., 24., 0., 0., 1., 60., 0., 32., 0., "
       "60., 24., 0., 0., 1., 60., 0., 32., 0., 60., 24., 0., 0., 1. ]\n" +
           valid_rest,
       "single-channel 2-D matrix"},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.name);
    const std::string path = dir + "/" + c.name + ".yaml";
    std::ofstream(path, std::ios::binary) << c.text;
    const absl::StatusOr<RawStereoCalibration> calib = LoadStereoCalibrationYaml(path);
    ASSERT_FALSE(calib.ok());
    EXPECT_EQ(calib.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_THAT(std::string(calib.status().message()), HasSubstr(c.message));
  }
}

// Every input fuzzing has found a crash with is kept in the seed corpus as
// regress_*; none may crash, and all are refused.
TEST(LoadStereoCalibrationYaml, FuzzRegressionCorpus) {
  const std::filesystem::path corpus =
      std::filesystem::path(VO_SOURCE_DIR) / "tests/fuzz/corpus/fuzz_stereo_yaml";
  int replayed = 0;
  for (const auto& entry : std::filesystem::directory_iterator(corpus)) {
    if (entry.path().filename().string().rfind("regress_", 0) != 0) continue;
    SCOPED_TRACE(entry.path().string());
    const absl::StatusOr<RawStereoCalibration> calib =
        LoadStereoCalibrationYaml(entry.path().string());
    EXPECT_EQ(calib.status().code(), absl::StatusCode::kInvalidArgument);
    ++replayed;
  }
  EXPECT_GE(replayed, 3);
}

// Renders a small Gaussian blob centred at `center` (sub-pixel).
cv::Mat BlobImage(const cv::Size& size, const cv::Point2d& center) {
  cv::Mat image(size, CV_8UC1, cv::Scalar(0));
  constexpr double kSigma = 1.5;
  for (int v = static_cast<int>(center.y) - 6; v <= static_cast<int>(center.y) + 6; ++v) {
    for (int u = static_cast<int>(center.x) - 6; u <= static_cast<int>(center.x) + 6; ++u) {
      if (u < 0 || v < 0 || u >= size.width || v >= size.height) continue;
      const double r2 = (u - center.x) * (u - center.x) + (v - center.y) * (v - center.y);
      image.at<uint8_t>(v, u) =
          cv::saturate_cast<uint8_t>(250.0 * std::exp(-r2 / (2 * kSigma * kSigma)));
    }
  }
  return image;
}

// Intensity-weighted centroid of the whole image.
cv::Point2d Centroid(const cv::Mat& image) {
  const cv::Moments m = cv::moments(image);
  EXPECT_GT(m.m00, 0.0) << "the blob left the image";
  return cv::Point2d(m.m10 / m.m00, m.m01 / m.m00);
}

TEST(StereoRectifier, RectifiedPointsShareRowsAndBaselineIsNormOfT) {
  const RawStereoCalibration calib = SyntheticRawCalibration();
  const absl::StatusOr<StereoRectifier> rectifier = StereoRectifier::Create(calib);
  ASSERT_TRUE(rectifier.ok()) << rectifier.status();
  const StereoRig& rig = rectifier->rig();
  ASSERT_TRUE(rig.Validate().ok());
  EXPECT_NEAR(rig.baseline_m, cv::norm(calib.T), 1e-9);
  EXPECT_EQ(rig.image_size, calib.image_size);

  // Points spread over the view at 6-12 m, projected through the raw
  // cameras (with distortion): x_right = R * x_left + T.
  std::vector<cv::Point3d> points;
  for (double x : {-1.0, 0.0, 1.0}) {
    for (double y : {-0.8, 0.1, 0.8}) {
      points.emplace_back(x, y, 6.0 + 1.5 * (x + y + 1.8));
    }
  }
  std::vector<cv::Point2d> left_px, right_px;
  cv::Mat rvec;
  cv::Rodrigues(cv::Mat(calib.R), rvec);
  cv::projectPoints(points, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), cv::Mat(calib.K1), calib.D1,
                    left_px);
  cv::projectPoints(points, rvec, cv::Mat(calib.T), cv::Mat(calib.K2), calib.D2, right_px);

  // The raw rows differ by several pixels, so the test is not trivially met.
  double max_raw_row_offset = 0.0;
  for (size_t i = 0; i < points.size(); ++i) {
    max_raw_row_offset = std::max(max_raw_row_offset, std::abs(left_px[i].y - right_px[i].y));
  }
  EXPECT_GT(max_raw_row_offset, 3.0);

  for (size_t i = 0; i < points.size(); ++i) {
    const cv::Mat left_raw = BlobImage(calib.image_size, left_px[i]);
    const cv::Mat right_raw = BlobImage(calib.image_size, right_px[i]);
    cv::Mat left, right;
    ASSERT_TRUE(rectifier->Rectify(left_raw, right_raw, &left, &right).ok());
    ASSERT_EQ(left.type(), CV_8UC1);
    ASSERT_EQ(left.size(), calib.image_size);
    const cv::Point2d l = Centroid(left);
    const cv::Point2d r = Centroid(right);
    EXPECT_NEAR(l.y, r.y, 0.5) << "point " << i;
    // Depth from disparity, back-projected: the distance from the left
    // camera centre is invariant under the rectifying rotation.
    const double disparity = l.x - r.x;
    ASSERT_GT(disparity, 0.0);
    const double z = rig.fx * rig.baseline_m / disparity;
    const cv::Point3d in_rectified((l.x - rig.cx) / rig.fx * z, (l.y - rig.cy) / rig.fy * z, z);
    EXPECT_NEAR(cv::norm(in_rectified), cv::norm(points[i]), 0.01 * cv::norm(points[i]))
        << "point " << i;
  }
}

TEST(StereoRectifier, RejectsWrongImages) {
  const absl::StatusOr<StereoRectifier> rectifier =
      StereoRectifier::Create(SyntheticRawCalibration());
  ASSERT_TRUE(rectifier.ok()) << rectifier.status();
  const cv::Mat good(480, 640, CV_8UC1, cv::Scalar(7));
  cv::Mat left, right;

  const cv::Mat kitti_sized(376, 1241, CV_8UC1, cv::Scalar(0));
  absl::Status status = rectifier->Rectify(kitti_sized, good, &left, &right);
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(status.message()),
              HasSubstr("left image is 1241x376, calibration expects 640x480"));

  status = rectifier->Rectify(good, cv::Mat(480, 640, CV_8UC3), &left, &right);
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(status.message()), HasSubstr("right image must be 8-bit grey"));

  status = rectifier->Rectify(good, cv::Mat(), &left, &right);
  EXPECT_THAT(std::string(status.message()), HasSubstr("right image is empty"));

  EXPECT_EQ(rectifier->Rectify(good, good, nullptr, &right).code(),
            absl::StatusCode::kInvalidArgument);

  // Outputs may alias the inputs.
  cv::Mat a = good.clone(), b = good.clone();
  EXPECT_TRUE(rectifier->Rectify(a, b, &a, &b).ok());
  EXPECT_EQ(a.size(), good.size());
}

TEST(StereoRectifier, RejectsSwappedAndVerticalPairs) {
  RawStereoCalibration swapped = SyntheticRawCalibration();
  swapped.T = -swapped.T;
  const absl::StatusOr<StereoRectifier> a = StereoRectifier::Create(swapped);
  EXPECT_EQ(a.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(a.status().message()), HasSubstr("baseline_m must be > 0"));

  RawStereoCalibration vertical = SyntheticRawCalibration();
  vertical.T = cv::Vec3d(0.001, -0.3, 0.0);
  const absl::StatusOr<StereoRectifier> b = StereoRectifier::Create(vertical);
  EXPECT_EQ(b.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(b.status().message()), HasSubstr("vertical"));
}

}  // namespace
}  // namespace vo
