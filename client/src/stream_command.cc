// vo_client stream: a sequence through vo_server over gRPC, with the same
// inputs, outputs and score as `vo_client run`.

#include <iostream>
#include <optional>
#include <string>
#include <vector>

#include "absl/flags/flag.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "commands.h"
#include "flags.h"
#include "grpc_commands.h"
#include "grpc_flags.h"
#include "vo/client/progress.h"
#include "vo/client/report.h"
#include "vo/client/stream_sequence.h"

namespace vo::client {
namespace {

// The flags that say how the frames travel; usage errors only.
absl::Status SendOptionsFromFlags(StreamSequenceOptions* options) {
  absl::StatusOr<SendFlags> send = SendFlagsFromFlags();
  if (!send.ok()) return send.status();
  options->encoding = send->encoding;
  options->jpeg_quality = send->jpeg_quality;
  options->stream = send->stream;
  // A start far in the future is a typo, not a plan.
  const double start_s = absl::GetFlag(FLAGS_start_at_unix_s);
  if (absl::UnixEpoch() + absl::Seconds(start_s) > absl::Now() + absl::Hours(1)) {
    return UsageError("--start_at_unix_s is more than an hour away");
  }
  if (start_s > 0.0) options->start_at = absl::UnixEpoch() + absl::Seconds(start_s);
  if (absl::GetFlag(FLAGS_preload)) {
    const int64_t max_mb = absl::GetFlag(FLAGS_preload_max_mb);
    if (max_mb <= 0) return UsageError("--preload_max_mb must be > 0");
    options->preload_max_bytes = max_mb * (int64_t{1} << 20);
  }
  absl::StatusOr<ChannelOptions> channel = ChannelOptionsFromFlags();
  if (!channel.ok()) return channel.status();
  options->channel = *std::move(channel);
  options->rpc_timeout = RpcTimeoutFromFlags();
  options->label = absl::GetFlag(FLAGS_label);
  options->keep_session = absl::GetFlag(FLAGS_keep_session);
  return absl::OkStatus();
}

void PrintStreamSummary(const StreamCommandOptions& command, const StreamSequenceReport& report,
                        const std::vector<std::string>& written) {
  const StreamResult& result = report.stream;
  std::ostream& summary = command.outputs.json ? std::cerr : std::cout;
  summary << FormatRunReport(report.run);
  summary << absl::StrFormat("%-18s %.2f ms p50, %.2f ms p99 (send -> pose)\n", "latency",
                             result.latency_p50_ms, result.latency_p99_ms);
  summary << absl::StrFormat("%-18s %.2f ms p50, %.2f ms p99 (latency - engine time)\n",
                             "added latency", result.added_latency_p50_ms,
                             result.added_latency_p99_ms);
  summary << absl::StrFormat("%-18s %d bytes (%s)\n", "sent", result.bytes_sent,
                             ToString(command.stream.encoding));
  summary << absl::StrFormat("%-18s %d reconnects, %d replayed frames\n", "link",
                             result.num_reconnects, result.num_replayed);
  summary << absl::StrFormat("%-18s %s%s\n", "session", report.session_id,
                             command.stream.keep_session ? " (kept open)" : " (closed)");
  for (const std::string& path : written) {
    summary << absl::StrFormat("%-18s %s\n", "wrote", path);
  }
  summary.flush();
}

JsonObject StreamJson(const StreamCommandOptions& command, const StreamSequenceReport& report) {
  const StreamResult& result = report.stream;
  JsonObject line = RunReportJson(report.run);
  line.AddRounded("latency_p50_ms", result.latency_p50_ms, 3);
  line.AddRounded("latency_p99_ms", result.latency_p99_ms, 3);
  line.AddRounded("added_latency_p50_ms", result.added_latency_p50_ms, 3);
  line.AddRounded("added_latency_p99_ms", result.added_latency_p99_ms, 3);
  line.AddInt("bytes_sent", result.bytes_sent);
  if (result.first_send_time != absl::InfinitePast()) {
    const auto unix_s = [](absl::Time t) { return absl::ToDoubleSeconds(t - absl::UnixEpoch()); };
    line.AddRounded("first_send_unix_s", unix_s(result.first_send_time), 3);
    line.AddRounded("last_answer_unix_s", unix_s(result.last_answer_time), 3);
  }
  line.AddInt("reconnects", result.num_reconnects);
  line.AddInt("redirects", result.num_redirects);
  line.AddInt("replayed_frames", result.num_replayed);
  line.AddString("session_id", report.session_id);
  line.AddString("encoding", ToString(command.stream.encoding));
  return line;
}

}  // namespace

absl::StatusOr<StreamCommandOptions> StreamCommandOptionsFromFlags() {
  absl::StatusOr<EngineOptionOverrides> overrides = EngineOverridesFromFlags();
  if (!overrides.ok()) return overrides.status();
  if (absl::Status s = RequireFlag("sequence", absl::GetFlag(FLAGS_sequence)); !s.ok()) return s;
  if (absl::Status s = RequireFlag("server", absl::GetFlag(FLAGS_server)); !s.ok()) return s;
  absl::StatusOr<SequenceFlags> common = SequenceFlagsFromFlags();
  if (!common.ok()) return common.status();
  StreamCommandOptions options;
  if (absl::Status s = SendOptionsFromFlags(&options.stream); !s.ok()) return s;
  absl::StatusOr<StereoOdometryOptions> engine = EngineOptionsFromFlags(*overrides);
  if (!engine.ok()) return engine.status();

  SetSequenceOptionsFromFlags(*common, *std::move(engine), &options.stream);
  options.outputs = RunOutputsFromFlags(*common);
  return options;
}

absl::Status CliStream() { return ParseThenRun(StreamCommandOptionsFromFlags, RunStreamCommand); }

absl::Status RunStreamCommand(const StreamCommandOptions& command) {
  StreamSequenceOptions options = command.stream;
  std::optional<ProgressBar> progress;
  int num_frames = 0;
  int answered = 0;
  // Kept as they arrive: if the stream fails for good (the server died and
  // never came back) the frames answered so far are still written.
  Trajectory answered_poses;
  options.on_start = [&](int frames) {
    num_frames = frames;
    progress.emplace(frames, StderrIsTerminal());
  };
  options.stream.on_pose = [&](const PoseRecord& pose) {
    ++answered;
    if (pose.error.ok()) {
      answered_poses.push_back(StampedPose{static_cast<double>(pose.result.timestamp_ns) * 1e-9,
                                           pose.result.world_from_cam});
    }
    progress->Update(
        answered, pose.error.ok()
                      ? absl::StrFormat("%s, %.1f ms", ToString(pose.result.state), pose.latency_ms)
                      : std::string("frame error"));
  };
  absl::StatusOr<StreamSequenceReport> report = StreamSequence(options);
  if (progress) progress->Finish();
  // Only a stream that ended early leaves a partial trajectory worth
  // keeping; a finished one with rejected frames writes nothing, like run.
  if (!report.ok() && answered < num_frames) {
    std::string kept;
    if (!command.outputs.output_path.empty() && !answered_poses.empty()) {
      absl::StatusOr<std::vector<std::string>> written = WriteRunOutputs(
          answered_poses, std::nullopt, command.outputs.output_path, command.outputs.format, "");
      kept =
          written.ok()
              ? absl::StrCat("; the ", answered_poses.size(), " of ", num_frames,
                             " frames answered before are in ", command.outputs.output_path)
              : absl::StrCat("; writing the answered frames failed: ", written.status().message());
    }
    return absl::Status(report.status().code(), absl::StrCat(report.status().message(), kept));
  }
  if (!report.ok()) return report.status();

  absl::StatusOr<std::vector<std::string>> written =
      WriteRunOutputs(report->run.trajectory, report->run.ground_truth, command.outputs.output_path,
                      command.outputs.format, command.outputs.plot_path);
  if (!written.ok()) return written.status();
  PrintStreamSummary(command, *report, *written);
  if (command.outputs.json) PrintJsonLine(StreamJson(command, *report));
  return absl::OkStatus();
}

}  // namespace vo::client
