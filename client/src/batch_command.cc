// vo_client batch: whole sequences distributed over several vo_server
// instances (StreamBatch), with a progress bar and the summary table.

#include <iostream>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "absl/flags/flag.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "absl/strings/strip.h"
#include "commands.h"
#include "flags.h"
#include "grpc_commands.h"
#include "grpc_flags.h"
#include "vo/client/batch_plan.h"
#include "vo/client/progress.h"
#include "vo/client/stream_batch.h"

ABSL_FLAG(std::string, servers, "",
          "batch: vo_server addresses, HOST:PORT[,HOST:PORT...] (default: --server)");
ABSL_FLAG(std::string, sequences, "",
          "batch: sequence folders, DIR[,DIR...] (or --root); outputs are "
          "named after the "
          "folders");
ABSL_FLAG(std::string, root, "",
          "batch: run every subfolder of this folder that holds a times.txt, "
          "by name");
ABSL_FLAG(std::string, output_dir, "",
          "batch: folder for the pose files, one OUTPUT_DIR/<sequence folder "
          "name>.txt each");
ABSL_FLAG(bool, write_stats, false,
          "batch: also write each sequence's per-frame CSV (the columns of run --stats, with the "
          "server's decode and Track() times) to OUTPUT_DIR/<sequence folder name>.csv");
ABSL_FLAG(int32_t, parallel, 0,
          "batch: sequences streamed at once over all servers; 0 = one per server");
ABSL_FLAG(int32_t, max_attempts, 3,
          "batch: attempts of one sequence (each on the least busy healthy "
          "server) before it "
          "is reported failed");
ABSL_FLAG(double, server_wait_s, 30.0,
          "batch: when no server has been healthy for this long, the sequences "
          "still waiting "
          "fail (UNAVAILABLE) instead of waiting for ever");

namespace vo::client {
namespace {

std::vector<std::string> SplitList(const std::string& text) {
  std::vector<std::string> items;
  for (absl::string_view item : absl::StrSplit(text, ',', absl::SkipWhitespace())) {
    items.emplace_back(absl::StripAsciiWhitespace(item));
  }
  return items;
}

// --servers, --parallel, --max_attempts and --server_wait_s.
absl::Status SchedulingFromFlags(StreamBatchOptions* options) {
  options->servers = SplitList(absl::GetFlag(FLAGS_servers));
  if (options->servers.empty()) options->servers = SplitList(absl::GetFlag(FLAGS_server));
  if (options->servers.empty()) return UsageError("--servers is required");
  BatchSchedulerOptions& scheduling = options->scheduling;
  scheduling.num_servers = static_cast<int>(options->servers.size());
  scheduling.parallel = absl::GetFlag(FLAGS_parallel);
  scheduling.max_attempts = absl::GetFlag(FLAGS_max_attempts);
  const double server_wait_s = absl::GetFlag(FLAGS_server_wait_s);
  if (!(server_wait_s >= 0.0)) return UsageError("--server_wait_s must be >= 0");
  scheduling.no_server_timeout = absl::Seconds(server_wait_s);
  if (absl::Status s = scheduling.Validate(); !s.ok()) {
    return UsageError(absl::StrCat("--parallel / --max_attempts: ", s.message()));
  }
  return absl::OkStatus();
}

// --sequences or --root: a bad list is a usage error, an unreadable folder a
// failure.
absl::Status SequencesFromFlags(StreamBatchOptions* options) {
  absl::StatusOr<std::vector<BatchSequence>> sequences =
      FindBatchSequences(SplitList(absl::GetFlag(FLAGS_sequences)), absl::GetFlag(FLAGS_root));
  if (!sequences.ok()) {
    if (sequences.status().code() == absl::StatusCode::kInvalidArgument) {
      return UsageError(sequences.status().message());
    }
    return sequences.status();
  }
  options->sequences = *std::move(sequences);
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<BatchCommandOptions> BatchCommandOptionsFromFlags() {
  absl::StatusOr<EngineOptionOverrides> overrides = EngineOverridesFromFlags();
  if (!overrides.ok()) return overrides.status();
  BatchCommandOptions command;
  StreamBatchOptions& options = command.batch;
  if (absl::Status s = SchedulingFromFlags(&options); !s.ok()) return s;
  options.output_dir = absl::GetFlag(FLAGS_output_dir);
  if (absl::Status s = RequireFlag("output_dir", options.output_dir); !s.ok()) return s;
  options.write_stats = absl::GetFlag(FLAGS_write_stats);
  absl::StatusOr<SequenceFlags> common = SequenceFlagsFromFlags();
  if (!common.ok()) return common.status();
  options.camera = common->camera;
  options.format = common->format;
  options.evaluation = common->evaluation;
  absl::StatusOr<SendFlags> send = SendFlagsFromFlags();
  if (!send.ok()) return send.status();
  options.encoding = send->encoding;
  options.jpeg_quality = send->jpeg_quality;
  options.stream = send->stream;
  // One set of TLS and token flags for every server of the batch.
  absl::StatusOr<ChannelOptions> channel = ChannelOptionsFromFlags();
  if (!channel.ok()) return channel.status();
  options.channel = *std::move(channel);
  options.rpc_timeout = RpcTimeoutFromFlags();
  options.calib_path = absl::GetFlag(FLAGS_calib);
  options.ground_truth_dir = absl::GetFlag(FLAGS_gt);
  command.json = absl::GetFlag(FLAGS_json);

  if (absl::Status s = SequencesFromFlags(&options); !s.ok()) return s;
  absl::StatusOr<StereoOdometryOptions> engine = EngineOptionsFromFlags(*overrides);
  if (!engine.ok()) return engine.status();
  options.engine = *std::move(engine);
  return command;
}

absl::Status CliBatch() { return ParseThenRun(BatchCommandOptionsFromFlags, RunBatchCommand); }

absl::Status RunBatchCommand(const BatchCommandOptions& command) {
  StreamBatchOptions options = command.batch;
  // Answers come from several gRPC threads; StreamBatch serialises the calls.
  std::optional<ProgressBar> bar;
  const int num_sequences = static_cast<int>(options.sequences.size());
  options.on_progress = [&bar, num_sequences](int answered, int total_frames, int done) {
    if (!bar) bar.emplace(total_frames, StderrIsTerminal());
    bar->Update(answered, absl::StrFormat("%d/%d sequences done", done, num_sequences));
  };
  absl::StatusOr<StreamBatchReport> report = StreamBatch(options);
  if (bar) bar->Finish();
  if (!report.ok()) return report.status();

  std::ostream& summary = command.json ? std::cerr : std::cout;
  summary << FormatBatchTable(report->sequences, report->totals);
  summary.flush();
  if (command.json) {
    std::fflush(stderr);
    std::cout << BatchJson(report->sequences, report->totals) << std::endl;
  }
  return report->totals.failed == 0 ? absl::OkStatus() : ReportedFailure();
}

}  // namespace vo::client
