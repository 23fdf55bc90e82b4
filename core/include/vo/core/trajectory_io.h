#ifndef VO_CORE_TRAJECTORY_IO_H_
#define VO_CORE_TRAJECTORY_IO_H_

#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "vo/core/rigid3.h"

namespace vo {

enum class TrajectoryFormat {
  kKitti,  // 12 numbers per line: the row-major [R | t] of world_from_cam.
  kTum,    // "t tx ty tz qx qy qz qw", t in seconds.
};
absl::StatusOr<TrajectoryFormat> ParseTrajectoryFormat(absl::string_view name);
absl::string_view ToString(TrajectoryFormat format);

struct StampedPose {
  double timestamp_s = 0.0;  // KITTI files carry none: the frame index is used.
  Rigid3d world_from_cam;
};
using Trajectory = std::vector<StampedPose>;

// Parses text in the given format; InvalidArgument names the line number and
// what is wrong with it (count of numbers, non-finite value). Blank lines and
// lines starting with '#' are skipped.
absl::StatusOr<Trajectory> ParseTrajectory(absl::string_view text, TrajectoryFormat format);
// Detects the format from the first data line (12 numbers KITTI, 8 TUM).
absl::StatusOr<Trajectory> ParseTrajectoryAutoDetect(absl::string_view text);
absl::StatusOr<Trajectory> ReadTrajectory(const std::string& path);  // auto-detect

// Full precision ("%.9e" for KITTI rows), one pose per line.
std::string FormatTrajectory(const Trajectory& trajectory, TrajectoryFormat format);
std::string FormatPose(const StampedPose& pose, TrajectoryFormat format);  // one line, no '\n'
absl::Status WriteTrajectory(const std::string& path, const Trajectory& trajectory,
                             TrajectoryFormat format);

std::vector<Rigid3d> PosesOf(const Trajectory& trajectory);

}  // namespace vo

#endif  // VO_CORE_TRAJECTORY_IO_H_
