// vo_client eval: scores an estimated trajectory against ground truth.

#include <iostream>
#include <string>

#include "absl/flags/flag.h"
#include "commands.h"
#include "flags.h"
#include "vo/client/report.h"
#include "vo/core/evaluation.h"
#include "vo/core/trajectory_io.h"

namespace vo::client {

int RunEvalCommand() {
  constexpr absl::string_view kCommand = "eval";
  const std::string gt_path = absl::GetFlag(FLAGS_gt);
  const std::string estimate_path = absl::GetFlag(FLAGS_estimate);
  if (absl::Status s = RequireFlag("gt", gt_path); !s.ok()) {
    return UsageError(kCommand, s.message());
  }
  if (absl::Status s = RequireFlag("estimate", estimate_path); !s.ok()) {
    return UsageError(kCommand, s.message());
  }
  absl::StatusOr<EvaluationOptions> options = EvaluationFromFlags();
  if (!options.ok()) return UsageError(kCommand, options.status().message());

  absl::StatusOr<Trajectory> gt = ReadTrajectory(gt_path);
  if (!gt.ok()) return Failure(kCommand, gt.status());
  absl::StatusOr<Trajectory> estimate = ReadTrajectory(estimate_path);
  if (!estimate.ok()) return Failure(kCommand, estimate.status());
  absl::StatusOr<EvaluationResult> result =
      EvaluateTrajectory(PosesOf(*gt), PosesOf(*estimate), *options);
  if (!result.ok()) return Failure(kCommand, result.status());

  const bool json = absl::GetFlag(FLAGS_json);
  std::ostream& summary = json ? std::cerr : std::cout;
  summary << FormatEvaluation(*result, options->segment_lengths_m);
  summary.flush();
  if (json) {
    JsonObject object;
    object.AddInt("frames", result->num_frames);
    AddEvaluationJson(*result, &object);
    PrintJsonLine(object);
  }
  return kExitOk;
}

}  // namespace vo::client
