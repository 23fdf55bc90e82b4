#include "vo/core/stereo_rig.h"

#include <algorithm>
#include <array>
#include <climits>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <exception>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <map>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <system_error>
#include <vector>

#include "absl/strings/ascii.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "absl/strings/string_view.h"

namespace vo {
namespace {

std::string SizeToString(const cv::Size& size) {
  return absl::StrFormat("%dx%d", size.width, size.height);
}

// The principal point of a rectified camera normally sits near the image
// centre. Rectification with alpha = 0 can push it off-centre, so allow it
// anywhere within the image extended by half its size on every side; beyond
// that the numbers almost certainly belong to another camera or image size.
constexpr double kPrincipalPointSlack = 0.5;

// Rows of a KITTI calib.txt, keyed by the label before ':' ("P0", "Tr", ...).
// Values are kept as text: only the rows we use are parsed as numbers, so a
// row we do not need (e.g. "calib_time: 09-Jan-2012") never causes an error.
std::map<std::string, std::string, std::less<>> SplitCalibrationRows(absl::string_view text) {
  std::map<std::string, std::string, std::less<>> rows;
  for (absl::string_view line : absl::StrSplit(text, '\n')) {
    line = absl::StripAsciiWhitespace(line);
    const size_t colon = line.find(':');
    if (line.empty() || colon == absl::string_view::npos) continue;
    std::string key(absl::StripAsciiWhitespace(line.substr(0, colon)));
    // First occurrence wins; KITTI files never repeat a label.
    rows.emplace(std::move(key), std::string(line.substr(colon + 1)));
  }
  return rows;
}

absl::StatusOr<std::array<double, 12>> ParseProjectionRow(
    const std::map<std::string, std::string, std::less<>>& rows, const std::string& key) {
  const auto it = rows.find(key);
  if (it == rows.end()) {
    return absl::InvalidArgumentError(absl::StrCat("calibration has no '", key, ":' row"));
  }
  const std::vector<absl::string_view> tokens =
      absl::StrSplit(it->second, absl::ByAnyChar(" \t\r"), absl::SkipEmpty());
  if (tokens.size() != 12) {
    return absl::InvalidArgumentError(
        absl::StrCat("calibration row '", key, ":' has ", tokens.size(),
                     " numbers, expected 12 (a 3x4 projection matrix)"));
  }
  std::array<double, 12> values{};
  for (size_t i = 0; i < tokens.size(); ++i) {
    if (!absl::SimpleAtod(tokens[i], &values[i])) {
      return absl::InvalidArgumentError(absl::StrCat("calibration row '", key, ":' value ", i + 1,
                                                     " ('", tokens[i], "') is not a number"));
    }
    if (!std::isfinite(values[i])) {
      return absl::InvalidArgumentError(absl::StrCat("calibration row '", key, ":' value ", i + 1,
                                                     " ('", tokens[i], "') is not finite"));
    }
  }
  return values;
}

// The largest matrix of a stereo calibration: a 14-coefficient distortion
// vector. OpenCV allocates rows x cols of a matrix node before it checks the
// data against them, so a few bytes claiming "rows: 3, cols: 1000000000"
// would ask for gigabytes; claims above this are refused unread.
constexpr int64_t kMaxMatrixEntries = 16;

// Reads a matrix node of a FileStorage as single-channel 2-D CV_64F. An
// absent node gives an empty matrix, which the caller decides about.
absl::StatusOr<cv::Mat> ReadMatNode(const cv::FileStorage& fs, const std::string& key,
                                    const std::string& path) {
  cv::Mat mat;
  try {
    const cv::FileNode node = fs[key];
    if (node.empty() || node.isNone()) return cv::Mat();
    if (node.isMap()) {
      // rows/cols of an opencv-matrix, sizes of an opencv-nd-matrix. OpenCV
      // reads a size that is not an integer as INT_MAX.
      std::vector<cv::FileNode> dims = {node["rows"], node["cols"]};
      for (const cv::FileNode dim : node["sizes"]) dims.push_back(dim);
      int64_t entries = 1;
      for (const cv::FileNode& dim : dims) {
        if (dim.empty() || dim.isNone()) continue;
        const int64_t n =
            dim.isInt() ? std::abs(static_cast<int64_t>(static_cast<int>(dim))) : int64_t{INT_MAX};
        entries = std::min(entries * n, kMaxMatrixEntries + 1);
      }
      if (entries > kMaxMatrixEntries) {
        return absl::InvalidArgumentError(
            absl::StrCat("'", path, "': key '", key, "' claims more than ", kMaxMatrixEntries,
                         " entries; calibration matrices are at most 3x3 or 1x14"));
      }
    }
    node >> mat;
    if (!mat.empty()) mat.convertTo(mat, CV_64F);
  } catch (const std::exception& e) {
    return absl::InvalidArgumentError(
        absl::StrCat("'", path, "': key '", key, "' is not a matrix: ", e.what()));
  }
  // cv::Matx conversions below assert both (a CV_Assert, i.e. a throw).
  if (!mat.empty() && (mat.dims != 2 || mat.channels() != 1)) {
    return absl::InvalidArgumentError(
        absl::StrCat("'", path, "': key '", key, "' must be a single-channel 2-D matrix, got ",
                     mat.dims, " dimensions and ", mat.channels(), " channel(s)"));
  }
  return mat;
}

absl::Status CheckIntrinsics(const cv::Matx33d& k, const char* name) {
  for (int i = 0; i < 9; ++i) {
    if (!std::isfinite(k.val[i])) {
      return absl::InvalidArgumentError(absl::StrCat(name, " has a non-finite entry"));
    }
  }
  if (k(0, 0) <= 0.0 || k(1, 1) <= 0.0) {
    return absl::InvalidArgumentError(
        absl::StrFormat("%s focal lengths must be > 0, got fx=%g fy=%g", name, k(0, 0), k(1, 1)));
  }
  if (k(2, 0) != 0.0 || k(2, 1) != 0.0 || std::abs(k(2, 2) - 1.0) > 1e-9) {
    return absl::InvalidArgumentError(absl::StrCat(name, " last row must be [0 0 1]"));
  }
  return absl::OkStatus();
}

absl::Status CheckDistortion(const cv::Mat& d, const char* name) {
  if (d.empty()) return absl::OkStatus();
  const int n = static_cast<int>(d.total());
  const bool vector_shape = d.rows == 1 || d.cols == 1;
  if (!vector_shape || d.channels() != 1 || (n != 4 && n != 5 && n != 8 && n != 12 && n != 14)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "%s must be a vector of 4, 5, 8, 12 or 14 coefficients, got %dx%d", name, d.rows, d.cols));
  }
  if (d.depth() != CV_64F) {
    return absl::InvalidArgumentError(absl::StrCat(name, " must be CV_64F"));
  }
  if (!cv::checkRange(d)) {
    return absl::InvalidArgumentError(absl::StrCat(name, " has a non-finite coefficient"));
  }
  return absl::OkStatus();
}

absl::Status CheckImage(const cv::Mat& image, const char* name, const cv::Size& expected_size) {
  if (image.empty()) {
    return absl::InvalidArgumentError(absl::StrCat(name, " image is empty"));
  }
  if (image.type() != CV_8UC1) {
    return absl::InvalidArgumentError(
        absl::StrCat(name, " image must be 8-bit grey (CV_8UC1), got ", image.channels(),
                     " channel(s) of depth ", image.depth()));
  }
  if (image.size() != expected_size) {
    return absl::InvalidArgumentError(absl::StrCat(name, " image is ", SizeToString(image.size()),
                                                   ", calibration expects ",
                                                   SizeToString(expected_size)));
  }
  return absl::OkStatus();
}

}  // namespace

absl::Status StereoRig::Validate() const {
  const std::pair<const char*, double> fields[] = {
      {"fx", fx}, {"fy", fy}, {"cx", cx}, {"cy", cy}, {"baseline_m", baseline_m}};
  for (const auto& [name, value] : fields) {
    if (!std::isfinite(value)) {
      return absl::InvalidArgumentError(
          absl::StrCat("stereo rig ", name, " is not finite (", value, ")"));
    }
  }
  if (fx <= 0.0) {
    return absl::InvalidArgumentError(absl::StrCat("stereo rig fx must be > 0, got ", fx));
  }
  if (fy <= 0.0) {
    return absl::InvalidArgumentError(absl::StrCat("stereo rig fy must be > 0, got ", fy));
  }
  if (baseline_m <= 0.0) {
    return absl::InvalidArgumentError(
        absl::StrCat("stereo rig baseline_m must be > 0, got ", baseline_m,
                     " (the right camera must sit to the right of the left one)"));
  }
  if (image_size.width <= 0 || image_size.height <= 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("stereo rig image_size must be non-empty, got ", SizeToString(image_size)));
  }
  const double w = image_size.width;
  const double h = image_size.height;
  if (cx < -kPrincipalPointSlack * w || cx > (1.0 + kPrincipalPointSlack) * w) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "stereo rig cx=%g is far outside the %s image", cx, SizeToString(image_size)));
  }
  if (cy < -kPrincipalPointSlack * h || cy > (1.0 + kPrincipalPointSlack) * h) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "stereo rig cy=%g is far outside the %s image", cy, SizeToString(image_size)));
  }
  return absl::OkStatus();
}

absl::StatusOr<StereoRig> ParseKittiCalibration(const std::string& text, CameraPair pair,
                                                cv::Size image_size) {
  const auto rows = SplitCalibrationRows(text);
  const bool gray = pair == CameraPair::kGray;
  const std::string left_key = gray ? "P0" : "P2";
  const std::string right_key = gray ? "P1" : "P3";
  absl::StatusOr<std::array<double, 12>> left = ParseProjectionRow(rows, left_key);
  if (!left.ok()) return left.status();
  absl::StatusOr<std::array<double, 12>> right = ParseProjectionRow(rows, right_key);
  if (!right.ok()) return right.status();
  const std::array<double, 12>& pl = *left;
  const std::array<double, 12>& pr = *right;
  if (pl[0] <= 0.0 || pr[0] <= 0.0) {
    return absl::InvalidArgumentError(
        absl::StrFormat("calibration rows '%s:' and '%s:' must have fx > 0 in their first "
                        "value, got %g and %g",
                        left_key, right_key, pl[0], pr[0]));
  }

  StereoRig rig;
  rig.fx = pl[0];
  rig.cx = pl[2];
  rig.fy = pl[5];
  rig.cy = pl[6];
  rig.image_size = image_size;
  if (gray) {
    // P0 is the reference camera (P0[3] = 0), P1 = K [I | -b e_x].
    rig.baseline_m = -pr[3] / pr[0];
  } else {
    // P2 and P3 are both offset from cam 0 (P[3] = -fx * x_offset), so the
    // pair's baseline is the difference of their offsets.
    rig.baseline_m = (pl[3] - pr[3]) / pl[0];
  }
  if (absl::Status s = rig.Validate(); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("calibration rows '", left_key, ":'/'",
                                                   right_key,
                                                   ":' give an invalid rig: ", s.message()));
  }
  return rig;
}

absl::StatusOr<StereoRig> LoadKittiCalibration(const std::string& path, CameraPair pair,
                                               cv::Size image_size) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) {
    return absl::NotFoundError(absl::StrCat("calibration file '", path, "' not found"));
  }
  std::ifstream in(path, std::ios::binary);
  const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (!in.is_open() || in.bad()) {
    return absl::InternalError(absl::StrCat("could not read '", path, "'"));
  }
  absl::StatusOr<StereoRig> rig = ParseKittiCalibration(text, pair, image_size);
  if (!rig.ok()) {
    return absl::Status(rig.status().code(),
                        absl::StrCat("'", path, "': ", rig.status().message()));
  }
  return rig;
}

absl::Status RawStereoCalibration::Validate() const {
  if (absl::Status s = CheckIntrinsics(K1, "K1"); !s.ok()) return s;
  if (absl::Status s = CheckIntrinsics(K2, "K2"); !s.ok()) return s;
  if (absl::Status s = CheckDistortion(D1, "D1"); !s.ok()) return s;
  if (absl::Status s = CheckDistortion(D2, "D2"); !s.ok()) return s;
  for (int i = 0; i < 9; ++i) {
    if (!std::isfinite(R.val[i])) {
      return absl::InvalidArgumentError("R has a non-finite entry");
    }
  }
  // stereoRectify assumes a proper rotation; a reflection or a scaled matrix
  // would silently give wrong maps. 1e-6 accepts matrices printed with ~7
  // significant digits.
  const double orthogonality = cv::norm(R.t() * R - cv::Matx33d::eye(), cv::NORM_INF);
  if (orthogonality > 1e-6 || cv::determinant(R) <= 0.0) {
    return absl::InvalidArgumentError(
        absl::StrFormat("R is not a rotation matrix (|R^T R - I| = %g, det = %g)", orthogonality,
                        cv::determinant(R)));
  }
  if (!std::isfinite(T[0]) || !std::isfinite(T[1]) || !std::isfinite(T[2])) {
    return absl::InvalidArgumentError("T has a non-finite entry");
  }
  if (cv::norm(T) <= 0.0) {
    return absl::InvalidArgumentError("T must be non-zero (baseline of 0 m)");
  }
  if (image_size.width <= 0 || image_size.height <= 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("image_size must be non-empty, got ", SizeToString(image_size)));
  }
  return absl::OkStatus();
}

absl::StatusOr<RawStereoCalibration> LoadStereoCalibrationYaml(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) {
    return absl::NotFoundError(absl::StrCat("stereo calibration file '", path, "' not found"));
  }
  cv::FileStorage fs;
  try {
    // The constructor-less open still throws on a syntax error, and not only
    // cv::Exception: some malformed files make the parser throw
    // std::length_error (found by tests/fuzz/fuzz_stereo_yaml).
    if (!fs.open(path, cv::FileStorage::READ)) {
      return absl::InvalidArgumentError(
          absl::StrCat("'", path, "' is not an OpenCV YAML/XML file"));
    }
  } catch (const std::exception& e) {
    return absl::InvalidArgumentError(absl::StrCat("'", path, "' does not parse: ", e.what()));
  }

  RawStereoCalibration calib;
  struct MatKey {
    const char* key;
    int rows, cols;  // required shape; 0 means "a vector of any length".
  };
  cv::Mat k1, d1, k2, d2, r, t;
  const std::pair<MatKey, cv::Mat*> keys[] = {{{"K1", 3, 3}, &k1}, {{"D1", 0, 0}, &d1},
                                              {{"K2", 3, 3}, &k2}, {{"D2", 0, 0}, &d2},
                                              {{"R", 3, 3}, &r},   {{"T", 3, 1}, &t}};
  for (const auto& [spec, out] : keys) {
    absl::StatusOr<cv::Mat> mat = ReadMatNode(fs, spec.key, path);
    if (!mat.ok()) return mat.status();
    const bool optional = spec.rows == 0;
    if (mat->empty() && !optional) {
      return absl::InvalidArgumentError(
          absl::StrCat("'", path, "' has no matrix '", spec.key, "'"));
    }
    *out = *mat;
  }
  // R may also be given as a 3-vector (Rodrigues), as cv::stereoCalibrate
  // users sometimes store it.
  if (r.total() == 3) {
    cv::Mat r_matrix;
    cv::Rodrigues(r.reshape(1, 3), r_matrix);
    r = r_matrix;
  }
  if (k1.size() != cv::Size(3, 3) || k2.size() != cv::Size(3, 3) || r.size() != cv::Size(3, 3)) {
    return absl::InvalidArgumentError(absl::StrCat("'", path, "': K1, K2 and R must be 3x3"));
  }
  if (t.total() != 3) {
    return absl::InvalidArgumentError(absl::StrCat("'", path, "': T must have 3 entries"));
  }
  calib.K1 = cv::Matx33d(k1);
  calib.K2 = cv::Matx33d(k2);
  calib.R = cv::Matx33d(r);
  calib.T = cv::Vec3d(t.reshape(1, 3));
  calib.D1 = d1.empty() ? cv::Mat() : d1.reshape(1, 1).clone();
  calib.D2 = d2.empty() ? cv::Mat() : d2.reshape(1, 1).clone();

  try {
    const cv::FileNode width = fs["image_width"];
    const cv::FileNode height = fs["image_height"];
    const cv::FileNode size = fs["image_size"];
    if (width.isInt() && height.isInt()) {
      calib.image_size = cv::Size(static_cast<int>(width), static_cast<int>(height));
    } else if (size.isSeq() && size.size() == 2 && size[0].isInt() && size[1].isInt()) {
      calib.image_size = cv::Size(static_cast<int>(size[0]), static_cast<int>(size[1]));
    } else {
      return absl::InvalidArgumentError(
          absl::StrCat("'", path,
                       "' needs integer image_width and image_height, or "
                       "image_size: [w, h]"));
    }
  } catch (const std::exception& e) {
    return absl::InvalidArgumentError(absl::StrCat("'", path, "': bad image size: ", e.what()));
  }

  if (absl::Status s = calib.Validate(); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("'", path, "': ", s.message()));
  }
  return calib;
}

absl::StatusOr<StereoRectifier> StereoRectifier::Create(const RawStereoCalibration& calib) {
  if (absl::Status s = calib.Validate(); !s.ok()) return s;

  StereoRectifier rectifier;
  cv::Mat r1, r2, p1, p2, q;
  try {
    // CALIB_ZERO_DISPARITY gives both cameras the same principal point, so a
    // point at infinity has zero disparity, as in KITTI's rectified images.
    // alpha = 0 crops to valid pixels only: no black borders for the feature
    // detector to fire on.
    cv::stereoRectify(cv::Mat(calib.K1), calib.D1, cv::Mat(calib.K2), calib.D2, calib.image_size,
                      cv::Mat(calib.R), cv::Mat(calib.T), r1, r2, p1, p2, q,
                      cv::CALIB_ZERO_DISPARITY, /*alpha=*/0.0, calib.image_size);
    cv::initUndistortRectifyMap(cv::Mat(calib.K1), calib.D1, r1, p1, calib.image_size, CV_32FC1,
                                rectifier.map_left_x_, rectifier.map_left_y_);
    cv::initUndistortRectifyMap(cv::Mat(calib.K2), calib.D2, r2, p2, calib.image_size, CV_32FC1,
                                rectifier.map_right_x_, rectifier.map_right_y_);
  } catch (const cv::Exception& e) {
    return absl::InvalidArgumentError(absl::StrCat("stereo rectification failed: ", e.what()));
  }

  // A mostly vertical pair is rectified with the offset in P2(1,3); our rig
  // model is horizontal only.
  if (std::abs(p2.at<double>(1, 3)) > std::abs(p2.at<double>(0, 3))) {
    return absl::InvalidArgumentError(
        "calibration describes a vertical stereo pair (T mostly along y); only "
        "horizontal pairs are supported");
  }
  StereoRig& rig = rectifier.rig_;
  rig.fx = p1.at<double>(0, 0);
  rig.fy = p1.at<double>(1, 1);
  rig.cx = p1.at<double>(0, 2);
  rig.cy = p1.at<double>(1, 2);
  rig.baseline_m = -p2.at<double>(0, 3) / p2.at<double>(0, 0);
  rig.image_size = calib.image_size;
  if (absl::Status s = rig.Validate(); !s.ok()) {
    return absl::InvalidArgumentError(
        absl::StrCat("rectified rig is invalid (is the left camera really on the left? "
                     "T.x should be negative): ",
                     s.message()));
  }
  return rectifier;
}

absl::Status StereoRectifier::Rectify(const cv::Mat& left_raw, const cv::Mat& right_raw,
                                      cv::Mat* left_rectified, cv::Mat* right_rectified) const {
  if (left_rectified == nullptr || right_rectified == nullptr) {
    return absl::InvalidArgumentError("output images must not be null");
  }
  if (map_left_x_.empty()) {
    return absl::FailedPreconditionError(
        "StereoRectifier was not built by StereoRectifier::Create");
  }
  const cv::Size expected = rig_.image_size;
  if (absl::Status s = CheckImage(left_raw, "left", expected); !s.ok()) return s;
  if (absl::Status s = CheckImage(right_raw, "right", expected); !s.ok()) return s;

  // Remap into fresh matrices: the outputs may alias the inputs, and remap
  // cannot work in place.
  cv::Mat left_out, right_out;
  try {
    cv::remap(left_raw, left_out, map_left_x_, map_left_y_, cv::INTER_LINEAR, cv::BORDER_CONSTANT,
              cv::Scalar(0));
    cv::remap(right_raw, right_out, map_right_x_, map_right_y_, cv::INTER_LINEAR,
              cv::BORDER_CONSTANT, cv::Scalar(0));
  } catch (const cv::Exception& e) {
    return absl::InternalError(absl::StrCat("remap failed: ", e.what()));
  }
  *left_rectified = left_out;
  *right_rectified = right_out;
  return absl::OkStatus();
}

}  // namespace vo
