// Fuzzes the pose-file parsers (KITTI and TUM, and the auto-detecting one the
// client's eval/plot commands use on files given on the command line).
//
// Invariants: every error is InvalidArgument with a message; every pose of an
// OK trajectory is finite with a unit quaternion; auto-detection agrees with
// parsing in the format it detected; writing an OK trajectory and parsing it
// again gives the same poses (up to the printed precision).

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string>

#include "fuzz_util.h"
#include "vo/core/trajectory_io.h"

namespace {

// Angle between two rotations, radians.
double RotationDistance(const Eigen::Quaterniond& a, const Eigen::Quaterniond& b) {
  return a.angularDistance(b);
}

void CheckTrajectory(const vo::Trajectory& trajectory, vo::TrajectoryFormat format) {
  for (size_t i = 0; i < trajectory.size(); ++i) {
    vo::fuzz::CheckPose(trajectory[i].world_from_cam, "parsed pose");
    VO_FUZZ_CHECK(std::isfinite(trajectory[i].timestamp_s), "parsed timestamp");
    if (format == vo::TrajectoryFormat::kKitti) {
      VO_FUZZ_CHECK(trajectory[i].timestamp_s == static_cast<double>(i),
                    "KITTI timestamps are frame indices");
    }
  }
}

void CheckRoundTrip(const vo::Trajectory& trajectory, vo::TrajectoryFormat format) {
  const std::string text = vo::FormatTrajectory(trajectory, format);
  const absl::StatusOr<vo::Trajectory> again = vo::ParseTrajectory(text, format);
  VO_FUZZ_CHECK(again.ok(), again.status().ToString());
  VO_FUZZ_CHECK(again->size() == trajectory.size(), "round trip changes the length");
  for (size_t i = 0; i < trajectory.size(); ++i) {
    const vo::Rigid3d& a = trajectory[i].world_from_cam;
    const vo::Rigid3d& b = (*again)[i].world_from_cam;
    // "%.9e" keeps 10 significant digits.
    VO_FUZZ_CHECK(RotationDistance(a.rotation, b.rotation) < 1e-6, "rotation round trip");
    const double scale = 1.0 + a.translation.cwiseAbs().maxCoeff();
    VO_FUZZ_CHECK((a.translation - b.translation).cwiseAbs().maxCoeff() <= 1e-8 * scale,
                  "translation round trip");
    const double t_scale = 1.0 + std::abs(trajectory[i].timestamp_s);
    VO_FUZZ_CHECK(std::abs(trajectory[i].timestamp_s - (*again)[i].timestamp_s) <= 1e-8 * t_scale,
                  "timestamp round trip");
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  for (const vo::TrajectoryFormat format :
       {vo::TrajectoryFormat::kKitti, vo::TrajectoryFormat::kTum}) {
    const absl::StatusOr<vo::Trajectory> trajectory = vo::ParseTrajectory(text, format);
    if (!trajectory.ok()) {
      vo::fuzz::CheckError(trajectory.status(), absl::StatusCode::kInvalidArgument,
                           "ParseTrajectory");
      continue;
    }
    if (vo::fuzz::Verbose()) {
      std::fprintf(stderr, "ParseTrajectory(%s): %zu poses\n",
                   std::string(vo::ToString(format)).c_str(), trajectory->size());
    }
    CheckTrajectory(*trajectory, format);
    CheckRoundTrip(*trajectory, format);
  }

  const absl::StatusOr<vo::Trajectory> detected = vo::ParseTrajectoryAutoDetect(text);
  if (!detected.ok()) {
    vo::fuzz::CheckError(detected.status(), absl::StatusCode::kInvalidArgument,
                         "ParseTrajectoryAutoDetect");
    return 0;
  }
  if (detected->empty()) return 0;
  // Both parsers can accept the same text only when it has no data line, so
  // exactly one of them must agree with the detector.
  const absl::StatusOr<vo::Trajectory> kitti =
      vo::ParseTrajectory(text, vo::TrajectoryFormat::kKitti);
  const absl::StatusOr<vo::Trajectory> tum = vo::ParseTrajectory(text, vo::TrajectoryFormat::kTum);
  VO_FUZZ_CHECK(kitti.ok() != tum.ok(), "auto-detect OK but not exactly one format parses");
  const vo::Trajectory& expected = kitti.ok() ? *kitti : *tum;
  VO_FUZZ_CHECK(expected.size() == detected->size(), "auto-detect changes the length");
  for (size_t i = 0; i < expected.size(); ++i) {
    VO_FUZZ_CHECK(expected[i].timestamp_s == (*detected)[i].timestamp_s, "auto-detect timestamp");
    VO_FUZZ_CHECK(
        expected[i].world_from_cam.translation == (*detected)[i].world_from_cam.translation,
        "auto-detect translation");
  }
  CheckTrajectory(*detected,
                  kitti.ok() ? vo::TrajectoryFormat::kKitti : vo::TrajectoryFormat::kTum);
  return 0;
}
