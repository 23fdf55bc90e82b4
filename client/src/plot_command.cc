// vo_client plot: draws a trajectory (and its ground truth) as a PNG.

#include <iostream>
#include <string>
#include <vector>

#include "absl/flags/flag.h"
#include "commands.h"
#include "flags.h"
#include "vo/client/report.h"
#include "vo/core/trajectory_io.h"
#include "vo/plot/trajectory_plot.h"

namespace vo::client {

int RunPlotCommand() {
  constexpr absl::string_view kCommand = "plot";
  const std::string estimate_path = absl::GetFlag(FLAGS_estimate);
  const std::string gt_path = absl::GetFlag(FLAGS_gt);
  const std::string output = absl::GetFlag(FLAGS_output);
  if (absl::Status s = RequireFlag("estimate", estimate_path); !s.ok()) {
    return UsageError(kCommand, s.message());
  }
  if (absl::Status s = RequireFlag("output", output); !s.ok()) {
    return UsageError(kCommand, s.message());
  }

  absl::StatusOr<Trajectory> estimate = ReadTrajectory(estimate_path);
  if (!estimate.ok()) return Failure(kCommand, estimate.status());
  std::vector<Rigid3d> gt;
  if (!gt_path.empty()) {
    absl::StatusOr<Trajectory> loaded = ReadTrajectory(gt_path);
    if (!loaded.ok()) return Failure(kCommand, loaded.status());
    gt = PosesOf(*loaded);
  }
  if (absl::Status s = CreateParentFolder(output); !s.ok()) return Failure(kCommand, s);
  if (absl::Status s = WriteTrajectoryPlot(output, PosesOf(*estimate), gt); !s.ok()) {
    return Failure(kCommand, s);
  }
  std::cout << "wrote " << output << "\n";
  return kExitOk;
}

}  // namespace vo::client
