#ifndef VO_CLIENT_SRC_FLAGS_H_
#define VO_CLIENT_SRC_FLAGS_H_

// Command-line flags of vo_client shared by several subcommands (run, eval,
// plot, synth, and the gRPC stream command), and the helpers that turn them
// into library inputs. Flags only the gRPC commands use are in grpc_flags.h
// (batch's own in batch_command.cc); cli.cc lists which command takes which.
//
// Exit codes: a flag that is missing or has a bad value is a usage error (2);
// an input file that is missing or invalid, or a run that fails, is a
// failure (1).

#include <cstdint>
#include <string>
#include <utility>

#include "absl/flags/declare.h"
#include "absl/flags/flag.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "vo/client/engine_config.h"
#include "vo/client/json.h"
#include "vo/client/sequence_input.h"
#include "vo/core/evaluation.h"
#include "vo/core/options.h"
#include "vo/core/stereo_rig.h"
#include "vo/core/trajectory_io.h"

// Input sequence and calibration.
ABSL_DECLARE_FLAG(std::string, sequence);
ABSL_DECLARE_FLAG(std::string, calib);
ABSL_DECLARE_FLAG(std::string, camera);
// Engine options.
ABSL_DECLARE_FLAG(std::string, config);
ABSL_DECLARE_FLAG(std::string, detector);
ABSL_DECLARE_FLAG(std::string, depth);
ABSL_DECLARE_FLAG(std::string, temporal);
ABSL_DECLARE_FLAG(int32_t, num_threads);
ABSL_DECLARE_FLAG(int32_t, max_features_per_bucket);
ABSL_DECLARE_FLAG(bool, print_config);
// Scoring and outputs.
ABSL_DECLARE_FLAG(std::string, gt);
ABSL_DECLARE_FLAG(std::string, estimate);
ABSL_DECLARE_FLAG(std::string, lengths);
ABSL_DECLARE_FLAG(std::string, output);
ABSL_DECLARE_FLAG(std::string, format);
ABSL_DECLARE_FLAG(std::string, stats);
ABSL_DECLARE_FLAG(std::string, plot);
ABSL_DECLARE_FLAG(bool, json);
// Synthetic sequences.
ABSL_DECLARE_FLAG(int32_t, frames);
ABSL_DECLARE_FLAG(uint64_t, seed);
ABSL_DECLARE_FLAG(std::string, trajectory);
ABSL_DECLARE_FLAG(double, frame_rate_hz);
ABSL_DECLARE_FLAG(int32_t, vehicles);

namespace vo::client {

inline constexpr int kExitOk = 0;
inline constexpr int kExitFailure = 1;
inline constexpr int kExitUsage = 2;

// How a command ends, as main maps it to the exit code: OK is kExitOk; a
// usage error (built by UsageError) is kExitUsage; anything else is
// kExitFailure. A usage error is an InvalidArgument marked as the command
// line's fault, so that it is told apart from an input file with an invalid
// value, which is a failure like any other bad input.
absl::Status UsageError(absl::string_view message);
bool IsUsageError(const absl::Status& status);
// A failure the command has already told the user about (health prints
// NOT_SERVING): exit 1 without a message.
absl::Status ReportedFailure();

// Prints what `status` means for the user on stderr and returns the exit
// code: for a usage error "vo_client <command>: <message>" and a pointer to
// --help; for a failure "vo_client <command>: error: <CODE>: <message>".
int ExitCode(absl::string_view command, const absl::Status& status);

// A usage error "--<name> is required" when `value` is empty.
absl::Status RequireFlag(absl::string_view name, const std::string& value);

// Flag values; usage errors naming the flag.
absl::StatusOr<CameraPair> CameraFromFlags();             // --camera
absl::StatusOr<TrajectoryFormat> FormatFromFlags();       // --format
absl::StatusOr<EvaluationOptions> EvaluationFromFlags();  // --lengths
absl::StatusOr<EngineOptionOverrides> EngineOverridesFromFlags();

// What every command that reads a sequence and writes its trajectory takes:
// --camera, --format and --lengths, each checked as above.
struct SequenceFlags {
  CameraPair camera;
  TrajectoryFormat format;
  EvaluationOptions evaluation;
};
absl::StatusOr<SequenceFlags> SequenceFlagsFromFlags();

// Engine options: defaults, then the --config file (a failure, not a usage
// error, when it is missing or invalid), then the overrides; validated.
absl::StatusOr<StereoOdometryOptions> EngineOptionsFromFlags(
    const EngineOptionOverrides& overrides);

// --sequence, --calib and the given camera pair.
SequenceInputOptions SequenceInputFromFlags(CameraPair camera);

// The trajectory outputs of run and stream: --output (in --format), --plot
// and --json.
struct RunOutputs {
  std::string output_path;  // empty: none
  TrajectoryFormat format = TrajectoryFormat::kKitti;
  std::string plot_path;  // empty: none
  bool json = false;
};
RunOutputs RunOutputsFromFlags(const SequenceFlags& flags);

// What RunSequenceOptions and StreamSequenceOptions share: --sequence,
// --calib, --gt, --stats and the parsed camera and lengths.
template <typename SequenceOptions>
void SetSequenceOptionsFromFlags(const SequenceFlags& flags, StereoOdometryOptions engine,
                                 SequenceOptions* options) {
  options->input = SequenceInputFromFlags(flags.camera);
  options->engine = std::move(engine);
  options->ground_truth_path = absl::GetFlag(FLAGS_gt);
  options->evaluation = flags.evaluation;
  options->stats_csv_path = absl::GetFlag(FLAGS_stats);
}

// Prints `json` as the last line of stdout.
void PrintJsonLine(const JsonObject& json);

}  // namespace vo::client

#endif  // VO_CLIENT_SRC_FLAGS_H_
