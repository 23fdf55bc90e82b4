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

absl::StatusOr<RunCommandOptions> RunCommandOptionsFromFlags() {
  // Flag values first: every usage error is reported before any work.
  absl::StatusOr<EngineOptionOverrides> overrides = EngineOverridesFromFlags();
  if (!overrides.ok()) return overrides.status();
  RunCommandOptions options;
  options.print_config = absl::GetFlag(FLAGS_print_config);
  if (!options.print_config) {
    if (absl::Status s = RequireFlag("sequence", absl::GetFlag(FLAGS_sequence)); !s.ok()) {
      return s;
    }
  }
  absl::StatusOr<SequenceFlags> common = SequenceFlagsFromFlags();
  if (!common.ok()) return common.status();
  absl::StatusOr<StereoOdometryOptions> engine = EngineOptionsFromFlags(*overrides);
  if (!engine.ok()) return engine.status();

  SetSequenceOptionsFromFlags(*common, *std::move(engine), &options.run);
  options.outputs = RunOutputsFromFlags(*common);
  return options;
}

absl::Status CliRun() { return ParseThenRun(RunCommandOptionsFromFlags, RunRunCommand); }

absl::Status RunRunCommand(const RunCommandOptions& command) {
  if (command.print_config) {
    std::cout << FormatEngineOptionsYaml(command.run.engine);
    return absl::OkStatus();
  }
  RunSequenceOptions options = command.run;
  std::optional<ProgressBar> progress;
  options.on_frame = [&progress](const FrameProgress& frame) {
    if (!progress) {
      progress.emplace(frame.num_frames, StderrIsTerminal(), stderr, frame.elapsed_s);
    }
    progress->Update(frame.index + 1,
                     absl::StrFormat("%s, %d inliers", ToString(frame.result->state),
                                     frame.result->num_inliers));
  };
  LOG(INFO) << "run: sequence " << options.input.dir
            << (options.input.calib_path.empty()
                    ? ""
                    : " (raw, rectified with " + options.input.calib_path + ")");
  absl::StatusOr<RunReport> report = RunSequence(options);
  if (progress) progress->Finish();
  if (!report.ok()) return report.status();

  absl::StatusOr<std::vector<std::string>> written =
      WriteRunOutputs(report->trajectory, report->ground_truth, command.outputs.output_path,
                      command.outputs.format, command.outputs.plot_path);
  if (!written.ok()) return written.status();

  // The human summary is data on stdout, unless stdout carries JSON.
  std::ostream& summary = command.outputs.json ? std::cerr : std::cout;
  summary << FormatRunReport(*report);
  if (!options.stats_csv_path.empty()) {
    summary << absl::StrFormat("%-18s %s\n", "wrote stats", options.stats_csv_path);
  }
  for (const std::string& path : *written) {
    summary << absl::StrFormat("%-18s %s\n", "wrote", path);
  }
  summary.flush();
  if (command.outputs.json) PrintJsonLine(RunReportJson(*report));
  return absl::OkStatus();
}

}  // namespace vo::client
