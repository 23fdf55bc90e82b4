// Writes the binary seed inputs of the fuzz corpora (images and serialized
// vo.v1.Frame messages) from 64x48 crops of the bundled KITTI frames, plus the
// calibration files FileStorage itself writes (so their syntax is exact).
// The text seeds (calib.txt, pose files) are committed as written by hand.
//
//   build-fuzz/bin/make_seeds SOURCE_DIR OUT_CORPUS_DIR
//
// Run once when the seed set changes; the output is committed under
// tests/fuzz/corpus/.

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <vector>

#include "proto_conversion.h"
#include "vo/core/options.h"
#include "vo/v1/visual_odometry.pb.h"

namespace {

const cv::Size kSize(64, 48);

void WriteFile(const std::string& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  if (!out) {
    std::fprintf(stderr, "could not write %s\n", path.c_str());
    std::exit(1);
  }
}

std::string Encode(const cv::Mat& image, const char* ext, std::vector<int> params = {}) {
  std::vector<uchar> buffer;
  if (!cv::imencode(ext, image, buffer, params)) {
    std::fprintf(stderr, "imencode %s failed\n", ext);
    std::exit(1);
  }
  return std::string(buffer.begin(), buffer.end());
}

cv::Mat Crop(const std::string& path, int x, int y) {
  const cv::Mat full = cv::imread(path, cv::IMREAD_GRAYSCALE);
  if (full.empty()) {
    std::fprintf(stderr, "could not read %s\n", path.c_str());
    std::exit(1);
  }
  return full(cv::Rect(cv::Point(x, y), kSize)).clone();
}

void SetImage(const cv::Mat& image, vo::v1::ImageEncoding encoding, vo::v1::Image* out) {
  out->set_encoding(encoding);
  switch (encoding) {
    case vo::v1::IMAGE_ENCODING_GRAY8:
      out->set_width(static_cast<uint32_t>(image.cols));
      out->set_height(static_cast<uint32_t>(image.rows));
      out->set_data(std::string(reinterpret_cast<const char*>(image.data), image.total()));
      break;
    case vo::v1::IMAGE_ENCODING_PNG:
      out->set_data(Encode(image, ".png"));
      break;
    case vo::v1::IMAGE_ENCODING_JPEG:
      out->set_data(Encode(image, ".jpg", {cv::IMWRITE_JPEG_QUALITY, 90}));
      break;
    default:
      break;
  }
}

void WriteCalibration(const std::string& path, cv::Size size, bool rodrigues, bool size_seq) {
  cv::FileStorage fs(path, cv::FileStorage::WRITE);
  const double f = 60.0 * size.width / 64.0;
  const cv::Mat k =
      (cv::Mat_<double>(3, 3) << f, 0, size.width / 2.0, 0, f, size.height / 2.0, 0, 0, 1);
  fs << "K1" << k << "D1" << (cv::Mat_<double>(1, 5) << -0.12, 0.02, 0.001, -0.0005, 0);
  fs << "K2" << k << "D2" << (cv::Mat_<double>(1, 4) << -0.11, 0.018, 0, 0);
  if (rodrigues) {
    fs << "R" << (cv::Mat_<double>(3, 1) << 0.001, -0.002, 0.0005);
  } else {
    fs << "R" << cv::Mat::eye(3, 3, CV_64F);
  }
  fs << "T" << (cv::Mat_<double>(3, 1) << -0.537, 0.002, -0.001);
  if (size_seq) {
    fs << "image_size"
       << "[" << size.width << size.height << "]";
  } else {
    fs << "image_width" << size.width << "image_height" << size.height;
  }
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 3) {
    std::fprintf(stderr, "usage: %s SOURCE_DIR OUT_CORPUS_DIR\n", argv[0]);
    return 2;
  }
  const std::string source = argv[1];
  const std::string out = argv[2];
  const std::string seq = source + "/tests/data/kitti00_sample";
  // A textured part of the road scene (cars and facades), in two frames.
  const cv::Mat left0 = Crop(seq + "/image_0/000000.png", 600, 180);
  const cv::Mat right0 = Crop(seq + "/image_1/000000.png", 600, 180);
  const cv::Mat left1 = Crop(seq + "/image_0/000001.png", 600, 180);
  const cv::Mat right1 = Crop(seq + "/image_1/000001.png", 600, 180);

  // fuzz_image_decode: grey, colour and 16-bit PNGs, a JPEG, a truncated PNG.
  const std::string img = out + "/fuzz_image_decode/";
  WriteFile(img + "gray.png", Encode(left0, ".png"));
  cv::Mat colour;
  cv::cvtColor(left0, colour, cv::COLOR_GRAY2BGR);
  colour.col(5).setTo(cv::Scalar(0, 0, 255));
  WriteFile(img + "colour.png", Encode(colour, ".png"));
  cv::Mat deep;
  left0.convertTo(deep, CV_16U, 256.0);
  WriteFile(img + "gray16.png", Encode(deep, ".png"));
  WriteFile(img + "gray.jpg", Encode(left0, ".jpg", {cv::IMWRITE_JPEG_QUALITY, 85}));
  WriteFile(img + "colour_progressive.jpg",
            Encode(colour, ".jpg", {cv::IMWRITE_JPEG_PROGRESSIVE, 1}));
  const std::string png = Encode(right0, ".png");
  WriteFile(img + "truncated.png", png.substr(0, png.size() / 2));

  // fuzz_frame: frames for a 64x48 session in every encoding, one with a
  // disparity map; frame_index doubles as the second timestamp (see the target).
  const std::string frames = out + "/fuzz_frame/";
  const int64_t t0 = 1317384506000000000;  // a KITTI raw-data epoch timestamp
  struct Seed {
    const char* name;
    vo::v1::ImageEncoding encoding;
    bool disparity;
  };
  const Seed seeds[] = {{"gray8", vo::v1::IMAGE_ENCODING_GRAY8, false},
                        {"png", vo::v1::IMAGE_ENCODING_PNG, false},
                        {"jpeg", vo::v1::IMAGE_ENCODING_JPEG, false},
                        {"gray8_disparity", vo::v1::IMAGE_ENCODING_GRAY8, true}};
  for (const Seed& seed : seeds) {
    for (int i = 0; i < 2; ++i) {
      vo::v1::Frame frame;
      frame.set_session_id("0123456789abcdef0123456789abcdef");
      frame.set_timestamp_ns(t0 + i * 103735900);
      frame.set_frame_index(static_cast<uint64_t>(t0 + (i + 1) * 103735900));
      SetImage(i == 0 ? left0 : left1, seed.encoding, frame.mutable_left());
      SetImage(i == 0 ? right0 : right1, seed.encoding, frame.mutable_right());
      if (seed.disparity) {
        cv::Mat disparity(kSize, CV_32FC1, cv::Scalar(12.5f));
        disparity.rowRange(0, 8).setTo(cv::Scalar(0.0f));  // "no depth" rows
        vo::v1::DisparityMap* d = frame.mutable_disparity();
        d->set_width(static_cast<uint32_t>(kSize.width));
        d->set_height(static_cast<uint32_t>(kSize.height));
        d->set_data(std::string(reinterpret_cast<const char*>(disparity.data),
                                disparity.total() * sizeof(float)));
      }
      WriteFile(frames + seed.name + "_" + std::to_string(i) + ".pb", frame.SerializeAsString());
    }
  }

  // fuzz_session_config: rectified and raw calibrations, default and
  // non-default options, an initial pose.
  const std::string sessions = out + "/fuzz_session_config/";
  {
    vo::v1::CreateSessionRequest request;
    vo::v1::RectifiedCalibration* rectified = request.mutable_calibration()->mutable_rectified();
    rectified->set_fx(60.0);
    rectified->set_fy(60.0);
    rectified->set_cx(32.0);
    rectified->set_cy(24.0);
    rectified->set_baseline_m(0.54);
    rectified->set_width(64);
    rectified->set_height(48);
    request.set_label("robot-7");
    WriteFile(sessions + "rectified_defaults.pb", request.SerializeAsString());

    vo::StereoOdometryOptions small;
    small.features.bucket_width_px = 16;
    small.features.bucket_height_px = 16;
    small.features.border_px = 5;
    small.stereo.max_disparity_px = 32;
    small.temporal.klt_window_px = 7;
    vo::wire::OptionsToProto(small, request.mutable_options());
    vo::v1::Rigid3* pose = request.mutable_world_from_cam0();
    pose->mutable_rotation()->set_w(0.9998);
    pose->mutable_rotation()->set_y(0.02);
    pose->mutable_translation()->set_x(1.5);
    WriteFile(sessions + "rectified_all_options_pose.pb", request.SerializeAsString());

    small.depth = vo::DepthSource::kStereoBm;
    small.dense.num_disparities = 16;
    small.dense.block_size = 9;
    request.clear_options();
    vo::wire::OptionsToProto(small, request.mutable_options());
    rectified->set_width(128);
    rectified->set_height(96);
    rectified->set_cx(64.0);
    rectified->set_cy(48.0);
    WriteFile(sessions + "rectified_stereo_bm.pb", request.SerializeAsString());

    small.depth = vo::DepthSource::kStereoSgbm;
    small.temporal.matcher = vo::TemporalMatcher::kDescriptor;
    small.features.detector = vo::DetectorType::kOrb;
    request.clear_options();
    vo::wire::OptionsToProto(small, request.mutable_options());
    WriteFile(sessions + "rectified_sgbm_orb.pb", request.SerializeAsString());
  }
  {
    vo::v1::CreateSessionRequest request;
    vo::v1::RawCalibration* raw = request.mutable_calibration()->mutable_raw();
    const double k[9] = {60, 0, 32, 0, 60, 24, 0, 0, 1};
    for (double v : k) raw->add_k1(v);
    for (double v : k) raw->add_k2(v);
    for (double v : {-0.12, 0.02, 0.001, -0.0005, 0.0}) raw->add_d1(v);
    for (double v : {-0.11, 0.018, 0.0, 0.0}) raw->add_d2(v);
    const double a = 0.002;
    for (double v :
         {std::cos(a), 0.0, std::sin(a), 0.0, 1.0, 0.0, -std::sin(a), 0.0, std::cos(a)}) {
      raw->add_r(v);
    }
    for (double v : {-0.537, 0.002, -0.001}) raw->add_t(v);
    raw->set_width(64);
    raw->set_height(48);
    WriteFile(sessions + "raw_64x48.pb", request.SerializeAsString());
  }

  // fuzz_stereo_yaml: YAML (matrix R and Rodrigues R), XML and JSON.
  const std::string yaml = out + "/fuzz_stereo_yaml/";
  WriteCalibration(yaml + "small.yml", kSize, false, false);
  WriteCalibration(yaml + "rodrigues_size_seq.yml", cv::Size(96, 64), true, true);
  WriteCalibration(yaml + "kitti_size.yml", cv::Size(1241, 376), false, false);
  WriteCalibration(yaml + "small.xml", kSize, false, true);
  WriteCalibration(yaml + "small.json", cv::Size(80, 60), true, false);
  std::printf("seeds written under %s\n", out.c_str());
  return 0;
}
