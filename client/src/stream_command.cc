// vo_client stream: a sequence through vo_server over gRPC, with the same
// inputs, outputs and score as `vo_client run`.

#include <glog/logging.h>

#include <iostream>
#include <memory>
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
#include "grpc_flags.h"
#include "vo/client/progress.h"
#include "vo/client/report.h"
#include "vo/client/sequence_input.h"
#include "vo/client/stream_client.h"
#include "vo/client/vo_service_client.h"
#include "vo/core/evaluation.h"

namespace vo::client {

int RunStreamCommand() {
  constexpr absl::string_view kCommand = "stream";
  absl::StatusOr<EngineOptionOverrides> overrides = EngineOverridesFromFlags();
  if (!overrides.ok()) return UsageError(kCommand, overrides.status().message());
  const std::string sequence = absl::GetFlag(FLAGS_sequence);
  if (absl::Status s = RequireFlag("sequence", sequence); !s.ok()) {
    return UsageError(kCommand, s.message());
  }
  if (absl::Status s = RequireFlag("server", absl::GetFlag(FLAGS_server)); !s.ok()) {
    return UsageError(kCommand, s.message());
  }
  absl::StatusOr<SequenceFlags> common = SequenceFlagsFromFlags();
  if (!common.ok()) return UsageError(kCommand, common.status().message());
  const SequenceFlags& sequence_flags = *common;
  absl::StatusOr<SendFlags> send = SendFlagsFromFlags();
  if (!send.ok()) return UsageError(kCommand, send.status().message());
  const FrameEncoding encoding = send->encoding;
  StreamOptions stream = send->stream;
  // A start far in the future is a typo, not a plan.
  if (absl::UnixEpoch() + absl::Seconds(absl::GetFlag(FLAGS_start_at_unix_s)) >
      absl::Now() + absl::Hours(1)) {
    return UsageError(kCommand, "--start_at_unix_s is more than an hour away");
  }

  absl::StatusOr<StereoOdometryOptions> engine = EngineOptionsFromFlags(*overrides);
  if (!engine.ok()) return Failure(kCommand, engine.status());
  absl::StatusOr<SequenceInput> input =
      SequenceInput::Open(SequenceInputFromFlags(sequence_flags.camera));
  if (!input.ok()) return Failure(kCommand, input.status());
  absl::StatusOr<std::optional<GroundTruth>> ground_truth =
      LoadGroundTruth(absl::GetFlag(FLAGS_gt), input->ground_truth_path(), input->num_frames());
  if (!ground_truth.ok()) return Failure(kCommand, ground_truth.status());
  // Opened before any frame is sent, so a bad path costs no server time.
  absl::StatusOr<std::unique_ptr<StatsCsvFile>> opened =
      StatsCsvFile::OpenIfWanted(absl::GetFlag(FLAGS_stats));
  if (!opened.ok()) return Failure(kCommand, opened.status());
  const std::unique_ptr<StatsCsvFile> stats = *std::move(opened);

  std::unique_ptr<FrameSource> source =
      MakeSequenceFrameSource(&*input, encoding, send->jpeg_quality);
  // Before the session exists, so a long preload cannot run into its idle
  // timeout.
  if (absl::GetFlag(FLAGS_preload)) {
    if (absl::GetFlag(FLAGS_preload_max_mb) <= 0) {
      return UsageError(kCommand, "--preload_max_mb must be > 0");
    }
    absl::StatusOr<std::unique_ptr<FrameSource>> loaded =
        PreloadFrames(*source, absl::GetFlag(FLAGS_preload_max_mb) * (int64_t{1} << 20));
    if (!loaded.ok()) return Failure(kCommand, loaded.status());
    source = *std::move(loaded);
  }

  const std::string server = absl::GetFlag(FLAGS_server);
  absl::StatusOr<ChannelOptions> channel = ChannelOptionsFromFlags();
  if (!channel.ok()) return UsageError(kCommand, channel.status().message());
  std::unique_ptr<VoServiceClient> client = VoServiceClient::Connect(*channel);
  std::string label = absl::GetFlag(FLAGS_label);
  if (label.empty()) label = absl::StrCat("vo_client stream ", sequence);
  SessionSpec spec = SessionSpecForSequence(*input, *engine, label);
  if (ground_truth->has_value()) spec.world_from_cam0 = StartPose(*ground_truth);
  absl::StatusOr<CreatedSession> session = client->CreateSession(spec, RpcTimeoutFromFlags());
  if (!session.ok()) {
    return Failure(kCommand, absl::Status(session.status().code(),
                                          absl::StrCat("CreateSession on ", server, ": ",
                                                       session.status().message())));
  }
  LOG(INFO) << "stream: session " << session->id << " on " << server << ", " << input->num_frames()
            << " frames as " << ToString(encoding)
            << (stream.rate_hz > 0 ? absl::StrFormat(" at %.1f Hz", stream.rate_hz)
                                   : std::string(", as fast as possible"));

  std::optional<ProgressBar> progress;
  progress.emplace(input->num_frames(), StderrIsTerminal());
  int answered = 0;
  // Kept as they arrive: if the stream fails for good (the server died and
  // never came back) the frames answered so far are still written.
  Trajectory answered_poses;
  absl::Status stats_status;
  stream.on_pose = [&](const PoseRecord& pose) {
    ++answered;
    if (pose.error.ok()) {
      answered_poses.push_back(StampedPose{static_cast<double>(pose.result.timestamp_ns) * 1e-9,
                                           pose.result.world_from_cam});
      // With the server's times: its decoding of the frame and Track().
      if (stats != nullptr && stats_status.ok()) {
        stats_status = stats->WriteRow(static_cast<int64_t>(pose.frame_index), pose.result,
                                       pose.server_decode_ms, pose.result.timings.total_ms);
      }
    }
    progress->Update(
        answered, pose.error.ok()
                      ? absl::StrFormat("%s, %.1f ms", ToString(pose.result.state), pose.latency_ms)
                      : std::string("frame error"));
  };
  if (const double start = absl::GetFlag(FLAGS_start_at_unix_s); start > 0.0) {
    const absl::Duration wait = absl::UnixEpoch() + absl::Seconds(start) - absl::Now();
    if (wait > absl::ZeroDuration()) absl::SleepFor(wait);
  }
  absl::StatusOr<StreamResult> result = StreamFrames(*client, session->id, *source, stream);
  progress->Finish();
  const bool keep = absl::GetFlag(FLAGS_keep_session);
  if (!keep) {
    if (absl::StatusOr<vo::v1::SessionInfo> closed =
            client->CloseSession(session->id, RpcTimeoutFromFlags());
        !closed.ok()) {
      LOG(WARNING) << "CloseSession: " << closed.status();
    }
  }
  if (!result.ok()) {
    std::string kept;
    if (!absl::GetFlag(FLAGS_output).empty() && !answered_poses.empty()) {
      absl::StatusOr<std::vector<std::string>> written = WriteRunOutputs(
          answered_poses, std::nullopt, absl::GetFlag(FLAGS_output), sequence_flags.format, "");
      kept =
          written.ok()
              ? absl::StrCat("; the ", answered_poses.size(), " of ", input->num_frames(),
                             " frames answered before are in ", absl::GetFlag(FLAGS_output))
              : absl::StrCat("; writing the answered frames failed: ", written.status().message());
    }
    return Failure(kCommand, absl::Status(result.status().code(),
                                          absl::StrCat(result.status().message(), kept)));
  }

  if (stats != nullptr) {
    if (stats_status.ok()) stats_status = stats->Close();
    if (!stats_status.ok()) return Failure(kCommand, stats_status);
  }

  RunReport report;
  std::vector<double> track_ms, decode_ms;
  std::optional<absl::Status> first_error;
  for (const PoseRecord& pose : result->poses) {
    if (!pose.error.ok()) {
      if (!first_error.has_value()) {
        first_error =
            absl::Status(pose.error.code(), absl::StrCat("frame ", pose.frame_index, " ('",
                                                         input->LeftImagePath(pose.source_index),
                                                         "'): ", pose.error.message()));
      }
      continue;
    }
    ++report.num_frames;
    if (pose.result.state == TrackingState::kLost) ++report.num_lost_frames;
    track_ms.push_back(pose.result.timings.total_ms);
    decode_ms.push_back(pose.server_decode_ms);
    report.trajectory.push_back(StampedPose{static_cast<double>(pose.result.timestamp_ns) * 1e-9,
                                            pose.result.world_from_cam});
  }
  report.median_track_ms = Median(track_ms);
  report.median_decode_ms = Median(decode_ms);
  report.fps = result->fps;
  report.wall_time_s = result->wall_time_s;
  report.ground_truth = *ground_truth;
  report.segment_lengths_m = sequence_flags.evaluation.segment_lengths_m;
  // Like run, a frame that could not be used fails the command: the
  // trajectory would have a hole and its score would be meaningless.
  if (first_error.has_value()) {
    return Failure(kCommand, absl::Status(first_error->code(),
                                          absl::StrCat(result->num_frame_errors,
                                                       " frame(s) rejected by the server; "
                                                       "first: ",
                                                       first_error->message())));
  }
  if (report.ground_truth.has_value()) {
    absl::StatusOr<EvaluationResult> score = EvaluateTrajectory(
        report.ground_truth->world_from_cam, PosesOf(report.trajectory), sequence_flags.evaluation);
    if (!score.ok()) return Failure(kCommand, score.status());
    report.evaluation = *std::move(score);
  }

  absl::StatusOr<std::vector<std::string>> written =
      WriteRunOutputs(report.trajectory, report.ground_truth, absl::GetFlag(FLAGS_output),
                      sequence_flags.format, absl::GetFlag(FLAGS_plot));
  if (!written.ok()) return Failure(kCommand, written.status());

  const bool json = absl::GetFlag(FLAGS_json);
  std::ostream& summary = json ? std::cerr : std::cout;
  summary << FormatRunReport(report);
  summary << absl::StrFormat("%-18s %.2f ms p50, %.2f ms p99 (send -> pose)\n", "latency",
                             result->latency_p50_ms, result->latency_p99_ms);
  summary << absl::StrFormat("%-18s %.2f ms p50, %.2f ms p99 (latency - engine time)\n",
                             "added latency", result->added_latency_p50_ms,
                             result->added_latency_p99_ms);
  summary << absl::StrFormat("%-18s %d bytes (%s)\n", "sent", result->bytes_sent,
                             ToString(encoding));
  summary << absl::StrFormat("%-18s %d reconnects, %d replayed frames\n", "link",
                             result->num_reconnects, result->num_replayed);
  summary << absl::StrFormat("%-18s %s%s\n", "session", session->id,
                             keep ? " (kept open)" : " (closed)");
  for (const std::string& path : *written) {
    summary << absl::StrFormat("%-18s %s\n", "wrote", path);
  }
  summary.flush();
  if (json) {
    JsonObject line = RunReportJson(report);
    line.AddRounded("latency_p50_ms", result->latency_p50_ms, 3);
    line.AddRounded("latency_p99_ms", result->latency_p99_ms, 3);
    line.AddRounded("added_latency_p50_ms", result->added_latency_p50_ms, 3);
    line.AddRounded("added_latency_p99_ms", result->added_latency_p99_ms, 3);
    line.AddInt("bytes_sent", result->bytes_sent);
    if (result->first_send_time != absl::InfinitePast()) {
      const auto unix_s = [](absl::Time t) { return absl::ToDoubleSeconds(t - absl::UnixEpoch()); };
      line.AddRounded("first_send_unix_s", unix_s(result->first_send_time), 3);
      line.AddRounded("last_answer_unix_s", unix_s(result->last_answer_time), 3);
    }
    line.AddInt("reconnects", result->num_reconnects);
    line.AddInt("redirects", result->num_redirects);
    line.AddInt("replayed_frames", result->num_replayed);
    line.AddString("session_id", session->id);
    line.AddString("encoding", ToString(encoding));
    PrintJsonLine(line);
  }
  return kExitOk;
}

}  // namespace vo::client
