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

absl::StatusOr<PlotCommandOptions> PlotCommandOptionsFromFlags() {
  PlotCommandOptions options;
  options.estimate_path = absl::GetFlag(FLAGS_estimate);
  options.gt_path = absl::GetFlag(FLAGS_gt);
  options.output_path = absl::GetFlag(FLAGS_output);
  if (absl::Status s = RequireFlag("estimate", options.estimate_path); !s.ok()) return s;
  if (absl::Status s = RequireFlag("output", options.output_path); !s.ok()) return s;
  return options;
}

absl::Status CliPlot() { return ParseThenRun(PlotCommandOptionsFromFlags, RunPlotCommand); }

absl::Status RunPlotCommand(const PlotCommandOptions& options) {
  absl::StatusOr<Trajectory> estimate = ReadTrajectory(options.estimate_path);
  if (!estimate.ok()) return estimate.status();
  std::vector<Rigid3d> gt;
  if (!options.gt_path.empty()) {
    absl::StatusOr<Trajectory> loaded = ReadTrajectory(options.gt_path);
    if (!loaded.ok()) return loaded.status();
    gt = PosesOf(*loaded);
  }
  if (absl::Status s = CreateParentFolder(options.output_path); !s.ok()) return s;
  if (absl::Status s = WriteTrajectoryPlot(options.output_path, PosesOf(*estimate), gt); !s.ok()) {
    return s;
  }
  std::cout << "wrote " << options.output_path << "\n";
  return absl::OkStatus();
}

}  // namespace vo::client
