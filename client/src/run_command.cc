// vo_client run: the engine in process over a sequence.

#include <glog/logging.h>

#include <iostream>
#include <optional>
#include <string>

#include "absl/flags/flag.h"
#include "absl/strings/str_format.h"
#include "commands.h"
#include "flags.h"
#include "vo/client/engine_config.h"
#include "vo/client/progress.h"
#include "vo/client/report.h"
#include "vo/client/run_sequence.h"

namespace vo::client {

int RunRunCommand() {
  constexpr absl::string_view kCommand = "run";
  // Flag values first: every usage error is reported before any work.
  absl::StatusOr<EngineOptionOverrides> overrides = EngineOverridesFromFlags();
  if (!overrides.ok()) return UsageError(kCommand, overrides.status().message());
  const bool print_config = absl::GetFlag(FLAGS_print_config);
  const std::string sequence = absl::GetFlag(FLAGS_sequence);
  if (!print_config) {
    if (absl::Status s = RequireFlag("sequence", sequence); !s.ok()) {
      return UsageError(kCommand, s.message());
    }
  }
  absl::StatusOr<SequenceFlags> common = SequenceFlagsFromFlags();
  if (!common.ok()) return UsageError(kCommand, common.status().message());
  const SequenceFlags& sequence_flags = *common;

  absl::StatusOr<StereoOdometryOptions> engine = EngineOptionsFromFlags(*overrides);
  if (!engine.ok()) return Failure(kCommand, engine.status());
  if (print_config) {
    std::cout << FormatEngineOptionsYaml(*engine);
    return kExitOk;
  }

  RunSequenceOptions options;
  options.input = SequenceInputFromFlags(sequence_flags.camera);
  options.engine = *engine;
  options.ground_truth_path = absl::GetFlag(FLAGS_gt);
  options.evaluation = sequence_flags.evaluation;
  options.stats_csv_path = absl::GetFlag(FLAGS_stats);

  std::optional<ProgressBar> progress;
  options.on_frame = [&progress](const FrameProgress& frame) {
    if (!progress) {
      progress.emplace(frame.num_frames, StderrIsTerminal(), stderr, frame.elapsed_s);
    }
    progress->Update(frame.index + 1,
                     absl::StrFormat("%s, %d inliers", ToString(frame.result->state),
                                     frame.result->num_inliers));
  };
  LOG(INFO) << "run: sequence " << sequence
            << (options.input.calib_path.empty()
                    ? ""
                    : " (raw, rectified with " + options.input.calib_path + ")");
  absl::StatusOr<RunReport> report = RunSequence(options);
  if (progress) progress->Finish();
  if (!report.ok()) return Failure(kCommand, report.status());

  absl::StatusOr<std::vector<std::string>> written =
      WriteRunOutputs(report->trajectory, report->ground_truth, absl::GetFlag(FLAGS_output),
                      sequence_flags.format, absl::GetFlag(FLAGS_plot));
  if (!written.ok()) return Failure(kCommand, written.status());

  const bool json = absl::GetFlag(FLAGS_json);
  // The human summary is data on stdout, unless stdout carries JSON.
  std::ostream& summary = json ? std::cerr : std::cout;
  summary << FormatRunReport(*report);
  if (!options.stats_csv_path.empty()) {
    summary << absl::StrFormat("%-18s %s\n", "wrote stats", options.stats_csv_path);
  }
  for (const std::string& path : *written) {
    summary << absl::StrFormat("%-18s %s\n", "wrote", path);
  }
  summary.flush();
  if (json) PrintJsonLine(RunReportJson(*report));
  return kExitOk;
}

}  // namespace vo::client
