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

absl::StatusOr<EvalCommandOptions> EvalCommandOptionsFromFlags() {
  EvalCommandOptions options;
  options.gt_path = absl::GetFlag(FLAGS_gt);
  options.estimate_path = absl::GetFlag(FLAGS_estimate);
  if (absl::Status s = RequireFlag("gt", options.gt_path); !s.ok()) return s;
  if (absl::Status s = RequireFlag("estimate", options.estimate_path); !s.ok()) return s;
  absl::StatusOr<EvaluationOptions> evaluation = EvaluationFromFlags();
  if (!evaluation.ok()) return evaluation.status();
  options.evaluation = *std::move(evaluation);
  options.json = absl::GetFlag(FLAGS_json);
  return options;
}

absl::Status CliEval() { return ParseThenRun(EvalCommandOptionsFromFlags, RunEvalCommand); }

absl::Status RunEvalCommand(const EvalCommandOptions& options) {
  absl::StatusOr<Trajectory> gt = ReadTrajectory(options.gt_path);
  if (!gt.ok()) return gt.status();
  absl::StatusOr<Trajectory> estimate = ReadTrajectory(options.estimate_path);
  if (!estimate.ok()) return estimate.status();
  absl::StatusOr<EvaluationResult> result =
      EvaluateTrajectory(PosesOf(*gt), PosesOf(*estimate), options.evaluation);
  if (!result.ok()) return result.status();

  std::ostream& summary = options.json ? std::cerr : std::cout;
  summary << FormatEvaluation(*result, options.evaluation.segment_lengths_m);
  summary.flush();
  if (options.json) {
    JsonObject object;
    object.AddInt("frames", result->num_frames);
    AddEvaluationJson(*result, &object);
    PrintJsonLine(object);
  }
  return absl::OkStatus();
}

}  // namespace vo::client
