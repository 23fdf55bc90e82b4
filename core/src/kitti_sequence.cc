#include "vo/core/kitti_sequence.h"

#include <cerrno>
#include <climits>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <opencv2/imgcodecs.hpp>
#include <string>
#include <system_error>
#include <utility>
#include <vector>

#include "absl/strings/ascii.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "absl/strings/string_view.h"

namespace vo {
namespace {

namespace fs = std::filesystem;

std::string SizeToString(const cv::Size& size) {
  return absl::StrFormat("%dx%d", size.width, size.height);
}

const char* LeftFolder(CameraPair camera) {
  return camera == CameraPair::kGray ? "image_0" : "image_2";
}
const char* RightFolder(CameraPair camera) {
  return camera == CameraPair::kGray ? "image_1" : "image_3";
}

std::string FramePath(const std::string& dir, const char* folder, int index) {
  return (fs::path(dir) / folder / absl::StrFormat("%06d.png", index)).string();
}

// Largest |t| in seconds whose nanosecond count still fits in an int64 with
// room to spare (about 292 years).
constexpr double kMaxAbsTimestampS = 9.0e9;

// times.txt: one timestamp in seconds per line, frame i on line i + 1. Blank
// lines are only accepted at the end (a trailing newline); anywhere else they
// would silently shift every later frame's timestamp.
absl::StatusOr<std::vector<int64_t>> ParseTimes(absl::string_view text, const std::string& path) {
  std::vector<int64_t> times_ns;
  const absl::string_view body = absl::StripTrailingAsciiWhitespace(text);
  if (body.empty()) {
    return absl::InvalidArgumentError(absl::StrCat("'", path, "' has no timestamps"));
  }
  int line_number = 0;
  for (absl::string_view line : absl::StrSplit(body, '\n')) {
    ++line_number;
    line = absl::StripAsciiWhitespace(line);
    double t_s = 0.0;
    if (!absl::SimpleAtod(line, &t_s)) {
      return absl::InvalidArgumentError(absl::StrCat("'", path, "' line ", line_number, ": '", line,
                                                     "' is not a timestamp in seconds"));
    }
    if (!std::isfinite(t_s) || std::abs(t_s) > kMaxAbsTimestampS) {
      return absl::InvalidArgumentError(absl::StrCat("'", path, "' line ", line_number,
                                                     ": timestamp '", line,
                                                     "' is not finite or out of range"));
    }
    const int64_t t_ns = std::llround(t_s * 1e9);
    // The engine rejects frames whose timestamp does not increase, so catch
    // it here, where the line number can still be named.
    if (!times_ns.empty() && t_ns <= times_ns.back()) {
      return absl::InvalidArgumentError(
          absl::StrCat("'", path, "' line ", line_number, ": timestamp ", line,
                       " s does not increase over the previous line"));
    }
    times_ns.push_back(t_ns);
  }
  return times_ns;
}

absl::StatusOr<cv::Mat> LoadGrayImage(const std::string& path) {
  absl::StatusOr<std::string> bytes = ReadFileToString(path);
  if (!bytes.ok()) return bytes.status();
  return DecodeGrayImage(*bytes, path);
}

std::optional<std::string> FindGroundTruth(const std::string& dir) {
  std::error_code ec;
  const fs::path own = fs::path(dir) / "poses.txt";
  if (fs::is_regular_file(own, ec)) return own.string();
  // A real KITTI download: dataset/sequences/NN with dataset/poses/NN.txt.
  // Normalise first so "seq/", "./seq" or "." still give the right NN.
  fs::path normal = fs::absolute(fs::path(dir), ec).lexically_normal();
  if (ec) return std::nullopt;
  if (normal.filename().empty()) normal = normal.parent_path();
  const std::string name = normal.filename().string();
  if (name.empty()) return std::nullopt;
  const fs::path kitti = normal.parent_path().parent_path() / "poses" / (name + ".txt");
  if (fs::is_regular_file(kitti, ec)) return kitti.string();
  return std::nullopt;
}

}  // namespace

absl::StatusOr<std::string> ReadFileToString(const std::string& path) {
  std::error_code ec;
  const fs::file_status status = fs::status(path, ec);
  if (!fs::exists(status)) {
    return absl::NotFoundError(absl::StrCat("file '", path, "' not found"));
  }
  if (fs::is_directory(status)) {
    return absl::NotFoundError(absl::StrCat("'", path, "' is a folder, not a file"));
  }
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    const int error = errno;
    return absl::InternalError(absl::StrCat("could not open '", path, "': ", std::strerror(error)));
  }
  std::string contents((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (in.bad()) {
    return absl::InternalError(absl::StrCat("could not read '", path, "'"));
  }
  return contents;
}

namespace {

bool StartsWith(const std::string& bytes, const unsigned char* magic, size_t n) {
  return bytes.size() >= n && std::memcmp(bytes.data(), magic, n) == 0;
}

// cv::imdecode picks its codec from the bytes, and besides PNG and JPEG it
// tries TIFF, WebP, JPEG 2000, OpenEXR, DICOM and more. Debian's DICOM library
// (GDCM) aborts the process on an assertion for some malformed files (found
// by fuzz_image_decode), so only the two formats the project reads reach it.
bool IsPngOrJpeg(const std::string& bytes) {
  static constexpr unsigned char kJpeg[] = {0xff, 0xd8, 0xff};  // SOI, then a marker
  return HasPngSignature(bytes) || StartsWith(bytes, kJpeg, sizeof(kJpeg));
}

}  // namespace

bool HasPngSignature(const std::string& bytes) {
  static constexpr unsigned char kPng[] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  return StartsWith(bytes, kPng, sizeof(kPng));
}

absl::StatusOr<cv::Mat> DecodeGrayImage(const std::string& bytes, const std::string& what) {
  if (bytes.empty()) {
    return absl::InvalidArgumentError(absl::StrCat("image '", what, "' is empty"));
  }
  if (!IsPngOrJpeg(bytes)) {
    return absl::InvalidArgumentError(
        absl::StrCat("image '", what, "' is not a PNG or JPEG file (no PNG or JPEG signature)"));
  }
  if (bytes.size() > static_cast<size_t>(INT_MAX)) {
    return absl::InvalidArgumentError(absl::StrCat("image '", what, "' is too large to decode"));
  }
  cv::Mat image;
  try {
    // imdecode only reads the buffer; the const_cast just fits cv::Mat's
    // constructor.
    const cv::Mat buffer(1, static_cast<int>(bytes.size()), CV_8UC1,
                         const_cast<char*>(bytes.data()));
    // IMREAD_GRAYSCALE converts colour and 16-bit images to 8-bit grey in the
    // codec, so KITTI's colour pair needs no extra step.
    image = cv::imdecode(buffer, cv::IMREAD_GRAYSCALE);
  } catch (const cv::Exception& e) {
    return absl::InvalidArgumentError(
        absl::StrCat("image '", what, "' could not be decoded: ", e.what()));
  }
  if (image.empty()) {
    return absl::InvalidArgumentError(
        absl::StrCat("image '", what, "' could not be decoded (corrupt or not PNG/JPEG)"));
  }
  if (image.type() != CV_8UC1) {
    return absl::InvalidArgumentError(
        absl::StrCat("image '", what, "' did not decode to 8-bit grey"));
  }
  return image;
}

absl::StatusOr<KittiSequence> KittiSequence::Open(const std::string& dir, CameraPair camera) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) {
    return absl::NotFoundError(absl::StrCat("KITTI sequence folder '", dir, "' not found"));
  }
  for (const char* folder : {LeftFolder(camera), RightFolder(camera)}) {
    const fs::path image_dir = fs::path(dir) / folder;
    if (!fs::is_directory(image_dir, ec)) {
      // KITTI ships the grey and the colour pairs as separate downloads.
      const bool gray = camera == CameraPair::kGray;
      const CameraPair other = gray ? CameraPair::kColor : CameraPair::kGray;
      std::string hint;
      if (fs::is_directory(fs::path(dir) / LeftFolder(other), ec) &&
          fs::is_directory(fs::path(dir) / RightFolder(other), ec)) {
        hint =
            absl::StrCat(" (this sequence has the ", gray ? "colour" : "grey", " pair ",
                         LeftFolder(other), "/", RightFolder(other), "; vo_client reads it with ",
                         gray ? "--camera=color" : "--camera=gray", ")");
      }
      return absl::NotFoundError(
          absl::StrCat("image folder '", image_dir.string(), "' not found", hint));
    }
  }

  KittiSequence sequence;
  sequence.dir_ = dir;
  sequence.camera_ = camera;

  const std::string times_path = (fs::path(dir) / "times.txt").string();
  absl::StatusOr<std::string> times_text = ReadFileToString(times_path);
  if (!times_text.ok()) return times_text.status();
  absl::StatusOr<std::vector<int64_t>> times = ParseTimes(*times_text, times_path);
  if (!times.ok()) return times.status();
  sequence.timestamps_ns_ = *std::move(times);

  // Existence only: a stat per file is cheap even for 4500 frames, whereas
  // decoding every image here would take seconds. Decoding errors surface in
  // LoadFrame, naming the file.
  for (int i = 0; i < sequence.num_frames(); ++i) {
    for (const std::string& path : {sequence.LeftImagePath(i), sequence.RightImagePath(i)}) {
      if (!fs::is_regular_file(path, ec)) {
        return absl::NotFoundError(absl::StrCat("image '", path, "' of frame ", i,
                                                " not found (times.txt lists ",
                                                sequence.num_frames(), " frames)"));
      }
    }
  }

  // calib.txt does not carry the image size: take it from the first frame.
  absl::StatusOr<cv::Mat> first = LoadGrayImage(sequence.LeftImagePath(0));
  if (!first.ok()) return first.status();

  const std::string calib_path = (fs::path(dir) / "calib.txt").string();
  absl::StatusOr<std::string> calib_text = ReadFileToString(calib_path);
  if (!calib_text.ok()) return calib_text.status();
  absl::StatusOr<StereoRig> rig = ParseKittiCalibration(*calib_text, camera, first->size());
  if (!rig.ok()) {
    return absl::Status(rig.status().code(),
                        absl::StrCat("'", calib_path, "': ", rig.status().message()));
  }
  sequence.rig_ = *rig;
  sequence.gt_path_ = FindGroundTruth(dir);
  return sequence;
}

std::string KittiSequence::LeftImagePath(int index) const {
  return FramePath(dir_, LeftFolder(camera_), index);
}

std::string KittiSequence::RightImagePath(int index) const {
  return FramePath(dir_, RightFolder(camera_), index);
}

absl::StatusOr<StereoFrame> KittiSequence::LoadFrame(int index) const {
  if (index < 0 || index >= num_frames()) {
    return absl::OutOfRangeError(
        absl::StrCat("frame ", index, " is out of range [0, ", num_frames(), ")"));
  }
  StereoFrame frame;
  frame.timestamp_ns = timestamps_ns_[index];

  const std::string left_path = LeftImagePath(index);
  absl::StatusOr<cv::Mat> left = LoadGrayImage(left_path);
  if (!left.ok()) return left.status();
  if (left->size() != rig_.image_size) {
    return absl::InvalidArgumentError(absl::StrCat(
        "left image '", left_path, "' is ", SizeToString(left->size()), ", calibration expects ",
        SizeToString(rig_.image_size), " (the size of the first left image)"));
  }
  const std::string right_path = RightImagePath(index);
  absl::StatusOr<cv::Mat> right = LoadGrayImage(right_path);
  if (!right.ok()) return right.status();
  if (right->size() != left->size()) {
    return absl::InvalidArgumentError(
        absl::StrCat("right image '", right_path, "' is ", SizeToString(right->size()),
                     ", but the left image is ", SizeToString(left->size())));
  }
  frame.left = *std::move(left);
  frame.right = *std::move(right);
  return frame;
}

}  // namespace vo
