#include "vo/core/trajectory_io.h"

#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <string>
#include <system_error>
#include <vector>

#include "absl/strings/ascii.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "vo/core/kitti_sequence.h"

namespace vo {
namespace {

constexpr int kKittiNumbers = 12;
constexpr int kTumNumbers = 8;

// Estimates written by other tools are printed with 6-7 significant digits,
// so their rotation blocks are orthonormal only to ~1e-6; 1e-3 accepts those
// and still rejects a file whose numbers are not rotations at all (wrong
// format, transposed columns, scaled matrices).
constexpr double kRotationTolerance = 1e-3;

// A data line split into numbers, with its 1-based line number.
struct DataLine {
  int line_number = 0;
  std::vector<double> values;
};

// Splits text into data lines; the first parse error names its line.
absl::StatusOr<std::vector<DataLine>> SplitDataLines(absl::string_view text) {
  std::vector<DataLine> lines;
  int line_number = 0;
  for (absl::string_view line : absl::StrSplit(text, '\n')) {
    ++line_number;
    line = absl::StripAsciiWhitespace(line);
    if (line.empty() || line.front() == '#') continue;
    DataLine data;
    data.line_number = line_number;
    for (absl::string_view token :
         absl::StrSplit(line, absl::ByAnyChar(" \t\r,"), absl::SkipEmpty())) {
      double value = 0.0;
      if (!absl::SimpleAtod(token, &value)) {
        return absl::InvalidArgumentError(
            absl::StrCat("line ", line_number, ": '", token, "' is not a number"));
      }
      if (!std::isfinite(value)) {
        return absl::InvalidArgumentError(absl::StrCat("line ", line_number, ": value ",
                                                       data.values.size() + 1, " ('", token,
                                                       "') is not finite"));
      }
      data.values.push_back(value);
    }
    lines.push_back(std::move(data));
  }
  return lines;
}

absl::StatusOr<StampedPose> KittiPoseFromLine(const DataLine& line, int index) {
  if (static_cast<int>(line.values.size()) != kKittiNumbers) {
    return absl::InvalidArgumentError(
        absl::StrCat("line ", line.line_number, ": expected ", kKittiNumbers,
                     " numbers (KITTI [R | t] row), found ", line.values.size()));
  }
  Eigen::Matrix<double, 3, 4> m;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 4; ++c) m(r, c) = line.values[4 * r + c];
  }
  const Eigen::Matrix3d rotation = m.leftCols<3>();
  const double orthogonality =
      (rotation.transpose() * rotation - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
  if (orthogonality > kRotationTolerance || rotation.determinant() <= 0.0) {
    return absl::InvalidArgumentError(
        absl::StrFormat("line %d: the 3x3 block is not a rotation (|R^T R - I| = %.3g, det = "
                        "%.3g)",
                        line.line_number, orthogonality, rotation.determinant()));
  }
  StampedPose pose;
  // KITTI rows carry no time: the frame index stands in for it.
  pose.timestamp_s = static_cast<double>(index);
  pose.world_from_cam = Rigid3d::FromMatrix3x4(m);
  return pose;
}

absl::StatusOr<StampedPose> TumPoseFromLine(const DataLine& line) {
  if (static_cast<int>(line.values.size()) != kTumNumbers) {
    return absl::InvalidArgumentError(
        absl::StrCat("line ", line.line_number, ": expected ", kTumNumbers,
                     " numbers (TUM 't tx ty tz qx qy qz qw'), found ", line.values.size()));
  }
  const std::vector<double>& v = line.values;
  // Eigen's constructor takes (w, x, y, z); the file stores x y z w.
  const Eigen::Quaterniond q(v[7], v[4], v[5], v[6]);
  if (std::abs(q.norm() - 1.0) > kRotationTolerance) {
    return absl::InvalidArgumentError(
        absl::StrFormat("line %d: quaternion has norm %.6g, expected a unit quaternion",
                        line.line_number, q.norm()));
  }
  StampedPose pose;
  pose.timestamp_s = v[0];
  pose.world_from_cam = Rigid3d(q, Eigen::Vector3d(v[1], v[2], v[3]));
  return pose;
}

absl::StatusOr<Trajectory> ParseLines(const std::vector<DataLine>& lines, TrajectoryFormat format) {
  Trajectory trajectory;
  trajectory.reserve(lines.size());
  for (const DataLine& line : lines) {
    absl::StatusOr<StampedPose> pose =
        format == TrajectoryFormat::kKitti
            ? KittiPoseFromLine(line, static_cast<int>(trajectory.size()))
            : TumPoseFromLine(line);
    if (!pose.ok()) return pose.status();
    trajectory.push_back(*pose);
  }
  return trajectory;
}

// Unique within the process, and the pid makes it unique across processes,
// so two writers of the same path never share a temporary file.
std::string TemporaryPathFor(const std::string& path) {
  static std::atomic<int> counter{0};
  return absl::StrCat(path, ".tmp.", static_cast<long>(::getpid()), ".", counter.fetch_add(1));
}

}  // namespace

absl::StatusOr<TrajectoryFormat> ParseTrajectoryFormat(absl::string_view name) {
  const std::string lower = absl::AsciiStrToLower(absl::StripAsciiWhitespace(name));
  if (lower == "kitti") return TrajectoryFormat::kKitti;
  if (lower == "tum") return TrajectoryFormat::kTum;
  return absl::InvalidArgumentError(
      absl::StrCat("unknown trajectory format '", name, "' (expected 'kitti' or 'tum')"));
}

absl::string_view ToString(TrajectoryFormat format) {
  switch (format) {
    case TrajectoryFormat::kKitti:
      return "kitti";
    case TrajectoryFormat::kTum:
      return "tum";
  }
  return "unknown";
}

absl::StatusOr<Trajectory> ParseTrajectory(absl::string_view text, TrajectoryFormat format) {
  absl::StatusOr<std::vector<DataLine>> lines = SplitDataLines(text);
  if (!lines.ok()) return lines.status();
  return ParseLines(*lines, format);
}

absl::StatusOr<Trajectory> ParseTrajectoryAutoDetect(absl::string_view text) {
  absl::StatusOr<std::vector<DataLine>> lines = SplitDataLines(text);
  if (!lines.ok()) return lines.status();
  // Nothing to detect in an empty file, and nothing lost either.
  if (lines->empty()) return Trajectory{};
  const DataLine& first = lines->front();
  TrajectoryFormat format;
  if (static_cast<int>(first.values.size()) == kKittiNumbers) {
    format = TrajectoryFormat::kKitti;
  } else if (static_cast<int>(first.values.size()) == kTumNumbers) {
    format = TrajectoryFormat::kTum;
  } else {
    return absl::InvalidArgumentError(
        absl::StrCat("line ", first.line_number, ": cannot detect the trajectory format from ",
                     first.values.size(), " numbers (expected 12 for KITTI or 8 for TUM)"));
  }
  return ParseLines(*lines, format);
}

absl::StatusOr<Trajectory> ReadTrajectory(const std::string& path) {
  absl::StatusOr<std::string> text = ReadFileToString(path);
  if (!text.ok()) return text.status();
  absl::StatusOr<Trajectory> trajectory = ParseTrajectoryAutoDetect(*text);
  if (!trajectory.ok()) {
    return absl::Status(trajectory.status().code(),
                        absl::StrCat("'", path, "' ", trajectory.status().message()));
  }
  return trajectory;
}

std::string FormatPose(const StampedPose& pose, TrajectoryFormat format) {
  if (format == TrajectoryFormat::kKitti) {
    const Eigen::Matrix<double, 3, 4> m = pose.world_from_cam.ToMatrix3x4();
    std::string line;
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 4; ++c) {
        if (!line.empty()) line += ' ';
        absl::StrAppendFormat(&line, "%.9e", m(r, c));
      }
    }
    return line;
  }
  const Eigen::Vector3d& t = pose.world_from_cam.translation;
  const Eigen::Quaterniond& q = pose.world_from_cam.rotation;
  // "%.9f" keeps nanoseconds of Unix-epoch timestamps (~1.3e9 s), which "%e"
  // with 9 digits would round to tenths of a second.
  return absl::StrFormat("%.9f %.9e %.9e %.9e %.9e %.9e %.9e %.9e", pose.timestamp_s, t.x(), t.y(),
                         t.z(), q.x(), q.y(), q.z(), q.w());
}

std::string FormatTrajectory(const Trajectory& trajectory, TrajectoryFormat format) {
  std::string text;
  for (const StampedPose& pose : trajectory) {
    text += FormatPose(pose, format);
    text += '\n';
  }
  return text;
}

absl::Status WriteTrajectory(const std::string& path, const Trajectory& trajectory,
                             TrajectoryFormat format) {
  for (size_t i = 0; i < trajectory.size(); ++i) {
    if (!trajectory[i].world_from_cam.IsFinite() || !std::isfinite(trajectory[i].timestamp_s)) {
      return absl::InvalidArgumentError(
          absl::StrCat("pose ", i, " is not finite; not writing '", path, "'"));
    }
  }
  const std::string text = FormatTrajectory(trajectory, format);

  // Write a temporary file beside the target and rename it over the target:
  // rename() is atomic within a file system, so readers (and a crash at any
  // point) see either the old file or the complete new one, never half.
  const std::string tmp_path = TemporaryPathFor(path);
  std::FILE* file = std::fopen(tmp_path.c_str(), "wb");
  if (file == nullptr) {
    return absl::ErrnoToStatus(errno, absl::StrCat("could not create '", tmp_path, "'"));
  }
  bool ok = std::fwrite(text.data(), 1, text.size(), file) == text.size();
  ok = std::fflush(file) == 0 && ok;
  // fsync so that after a power loss the rename cannot point at empty data.
  ok = ::fsync(::fileno(file)) == 0 && ok;
  const int write_errno = errno;
  ok = std::fclose(file) == 0 && ok;
  std::error_code ec;
  if (!ok) {
    std::filesystem::remove(tmp_path, ec);
    return absl::ErrnoToStatus(write_errno, absl::StrCat("could not write '", tmp_path, "'"));
  }
  std::filesystem::rename(tmp_path, path, ec);
  if (ec) {
    std::error_code ignored;
    std::filesystem::remove(tmp_path, ignored);
    return absl::ErrnoToStatus(ec.value(),
                               absl::StrCat("could not rename '", tmp_path, "' to '", path, "'"));
  }
  return absl::OkStatus();
}

std::vector<Rigid3d> PosesOf(const Trajectory& trajectory) {
  std::vector<Rigid3d> poses;
  poses.reserve(trajectory.size());
  for (const StampedPose& pose : trajectory) poses.push_back(pose.world_from_cam);
  return poses;
}

}  // namespace vo
