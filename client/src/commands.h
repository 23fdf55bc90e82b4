#ifndef VO_CLIENT_SRC_COMMANDS_H_
#define VO_CLIENT_SRC_COMMANDS_H_

// The vo_client commands. Each is a function over its parsed options, which
// reads no flag; a ...FromFlags function builds those options from the
// command line. Both return OK, a usage error (IsUsageError, exit 2) or a
// failure (exit 1); see ExitCode in flags.h.

#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "flags.h"
#include "vo/client/run_sequence.h"
#include "vo/core/evaluation.h"
#include "vo/core/trajectory_io.h"
#include "vo/sim/synthetic_sequence.h"

namespace vo::client {

// What the command table calls: the command's flags, then the command.
absl::Status CliRun();
absl::Status CliEval();
absl::Status CliPlot();
absl::Status CliSynth();
// gRPC commands (stand-ins that fail in a build without the service).
absl::Status CliStream();
absl::Status CliWatch();
absl::Status CliSessions();
absl::Status CliHealth();
absl::Status CliBatch();

// What every Cli* function does.
template <typename Options>
absl::Status ParseThenRun(absl::StatusOr<Options> (*parse)(), absl::Status (*run)(const Options&)) {
  absl::StatusOr<Options> options = parse();
  if (!options.ok()) return options.status();
  return run(*options);
}

// run: the engine in process on a sequence.
struct RunCommandOptions {
  RunSequenceOptions run;  // its on_frame is set by the command
  // Print the resolved engine options as YAML instead of running.
  bool print_config = false;
  RunOutputs outputs;
};
absl::StatusOr<RunCommandOptions> RunCommandOptionsFromFlags();
absl::Status RunRunCommand(const RunCommandOptions& options);

// eval: scores an estimate against ground truth.
struct EvalCommandOptions {
  std::string gt_path;
  std::string estimate_path;
  EvaluationOptions evaluation;
  bool json = false;
};
absl::StatusOr<EvalCommandOptions> EvalCommandOptionsFromFlags();
absl::Status RunEvalCommand(const EvalCommandOptions& options);

// plot: a trajectory PNG.
struct PlotCommandOptions {
  std::string estimate_path;
  std::string gt_path;  // empty: no ground truth drawn
  std::string output_path;
};
absl::StatusOr<PlotCommandOptions> PlotCommandOptionsFromFlags();
absl::Status RunPlotCommand(const PlotCommandOptions& options);

// synth: writes a synthetic sequence.
struct SynthCommandOptions {
  std::string output_dir;
  SyntheticSequenceOptions sequence;  // validated
};
absl::StatusOr<SynthCommandOptions> SynthCommandOptionsFromFlags();
absl::Status RunSynthCommand(const SynthCommandOptions& options);

}  // namespace vo::client

#endif  // VO_CLIENT_SRC_COMMANDS_H_
