#include "vo/client/sequence_input.h"

#include <cmath>
#include <filesystem>
#include <string>
#include <system_error>
#include <utility>

#include "absl/strings/ascii.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"

namespace vo::client {
namespace {

namespace fs = std::filesystem;

const char* LeftFolder(CameraPair camera) {
  return camera == CameraPair::kGray ? "image_0" : "image_2";
}
const char* RightFolder(CameraPair camera) {
  return camera == CameraPair::kGray ? "image_1" : "image_3";
}

// times.txt of a raw sequence, read with the same rules as KittiSequence:
// one timestamp in seconds per line, strictly increasing.
absl::StatusOr<std::vector<int64_t>> ReadTimes(const std::string& path) {
  absl::StatusOr<std::string> text = ReadFileToString(path);
  if (!text.ok()) return text.status();
  const absl::string_view body = absl::StripTrailingAsciiWhitespace(*text);
  if (body.empty()) {
    return absl::InvalidArgumentError(absl::StrCat("'", path, "' has no timestamps"));
  }
  std::vector<int64_t> times_ns;
  int line_number = 0;
  for (absl::string_view line : absl::StrSplit(body, '\n')) {
    ++line_number;
    line = absl::StripAsciiWhitespace(line);
    double t_s = 0.0;
    if (!absl::SimpleAtod(line, &t_s) || !std::isfinite(t_s) || std::abs(t_s) > 9e9) {
      return absl::InvalidArgumentError(absl::StrCat("'", path, "' line ", line_number, ": '", line,
                                                     "' is not a timestamp in seconds"));
    }
    const int64_t t_ns = std::llround(t_s * 1e9);
    if (!times_ns.empty() && t_ns <= times_ns.back()) {
      return absl::InvalidArgumentError(
          absl::StrCat("'", path, "' line ", line_number, ": timestamp does not increase"));
    }
    times_ns.push_back(t_ns);
  }
  return times_ns;
}

absl::StatusOr<cv::Mat> LoadGray(const std::string& path) {
  absl::StatusOr<std::string> bytes = ReadFileToString(path);
  if (!bytes.ok()) return bytes.status();
  return DecodeGrayImage(*bytes, path);
}

}  // namespace

absl::StatusOr<SequenceInput> SequenceInput::Open(const SequenceInputOptions& options) {
  std::error_code ec;
  if (options.dir.empty()) return absl::InvalidArgumentError("no sequence folder given");
  if (!fs::is_directory(options.dir, ec)) {
    return absl::NotFoundError(absl::StrCat("sequence folder '", options.dir, "' not found"));
  }
  SequenceInput input;
  input.options_ = options;

  if (options.calib_path.empty()) {
    absl::StatusOr<KittiSequence> kitti = KittiSequence::Open(options.dir, options.camera);
    if (!kitti.ok()) return kitti.status();
    input.timestamps_ns_ = kitti->timestamps_ns();
    input.rig_ = kitti->rig();
    input.gt_path_ = kitti->ground_truth_path();
    input.kitti_ = *std::move(kitti);
    return input;
  }

  absl::StatusOr<RawStereoCalibration> calib = LoadStereoCalibrationYaml(options.calib_path);
  if (!calib.ok()) return calib.status();
  absl::StatusOr<StereoRectifier> rectifier = StereoRectifier::Create(*calib);
  if (!rectifier.ok()) {
    return absl::Status(rectifier.status().code(),
                        absl::StrCat("'", options.calib_path, "': ", rectifier.status().message()));
  }
  for (const char* folder : {LeftFolder(options.camera), RightFolder(options.camera)}) {
    const fs::path image_dir = fs::path(options.dir) / folder;
    if (!fs::is_directory(image_dir, ec)) {
      return absl::NotFoundError(absl::StrCat("image folder '", image_dir.string(), "' not found"));
    }
  }
  absl::StatusOr<std::vector<int64_t>> times =
      ReadTimes((fs::path(options.dir) / "times.txt").string());
  if (!times.ok()) return times.status();
  input.timestamps_ns_ = *std::move(times);
  input.raw_ = *calib;
  input.rig_ = rectifier->rig();
  input.rectifier_ = *std::move(rectifier);
  // Existence only (a stat per file); decoding errors surface in LoadFrame.
  for (int i = 0; i < input.num_frames(); ++i) {
    for (const std::string& path : {input.LeftImagePath(i), input.RightImagePath(i)}) {
      if (!fs::is_regular_file(path, ec)) {
        return absl::NotFoundError(absl::StrCat("image '", path, "' of frame ", i,
                                                " not found (times.txt lists ", input.num_frames(),
                                                " frames)"));
      }
    }
  }
  const fs::path gt = fs::path(options.dir) / "poses.txt";
  if (fs::is_regular_file(gt, ec)) input.gt_path_ = gt.string();
  return input;
}

std::string SequenceInput::LeftImagePath(int index) const {
  if (kitti_) return kitti_->LeftImagePath(index);
  return (fs::path(options_.dir) / LeftFolder(options_.camera) / absl::StrFormat("%06d.png", index))
      .string();
}

std::string SequenceInput::RightImagePath(int index) const {
  if (kitti_) return kitti_->RightImagePath(index);
  return (fs::path(options_.dir) / RightFolder(options_.camera) /
          absl::StrFormat("%06d.png", index))
      .string();
}

absl::StatusOr<StereoFrame> SequenceInput::LoadFrame(int index) const {
  if (kitti_) return kitti_->LoadFrame(index);
  if (index < 0 || index >= num_frames()) {
    return absl::OutOfRangeError(
        absl::StrCat("frame ", index, " is out of range [0, ", num_frames(), ")"));
  }
  const std::string left_path = LeftImagePath(index);
  const std::string right_path = RightImagePath(index);
  absl::StatusOr<cv::Mat> left = LoadGray(left_path);
  if (!left.ok()) return left.status();
  absl::StatusOr<cv::Mat> right = LoadGray(right_path);
  if (!right.ok()) return right.status();
  const cv::Size expected = raw_->image_size;
  const auto check_size = [&](const std::string& path, const cv::Mat& image) {
    if (image.size() == expected) return absl::OkStatus();
    return absl::InvalidArgumentError(
        absl::StrFormat("image '%s' is %dx%d, the calibration '%s' expects %dx%d", path, image.cols,
                        image.rows, options_.calib_path, expected.width, expected.height));
  };
  if (absl::Status s = check_size(left_path, *left); !s.ok()) return s;
  if (absl::Status s = check_size(right_path, *right); !s.ok()) return s;
  StereoFrame frame;
  frame.timestamp_ns = timestamps_ns_[index];
  if (absl::Status s = rectifier_->Rectify(*left, *right, &frame.left, &frame.right); !s.ok()) {
    return absl::Status(s.code(),
                        absl::StrCat("frame ", index, " ('", left_path, "'): ", s.message()));
  }
  return frame;
}

}  // namespace vo::client
