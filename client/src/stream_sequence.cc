#include "vo/client/stream_sequence.h"

#include <glog/logging.h>

#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/time/clock.h"

namespace vo::client {
namespace {

// Everything checked before the server is contacted.
struct PreparedSequence {
  std::optional<SequenceInput> input;
  std::optional<GroundTruth> ground_truth;
  std::unique_ptr<StatsCsvFile> stats;
};

absl::StatusOr<PreparedSequence> Prepare(const StreamSequenceOptions& options) {
  PreparedSequence prepared;
  absl::StatusOr<SequenceInput> input = SequenceInput::Open(options.input);
  if (!input.ok()) return input.status();
  prepared.input = *std::move(input);
  absl::StatusOr<std::optional<GroundTruth>> ground_truth = LoadGroundTruth(
      options.ground_truth_path, prepared.input->ground_truth_path(), prepared.input->num_frames());
  if (!ground_truth.ok()) return ground_truth.status();
  prepared.ground_truth = *std::move(ground_truth);
  absl::StatusOr<std::unique_ptr<StatsCsvFile>> stats =
      StatsCsvFile::OpenIfWanted(options.stats_csv_path);
  if (!stats.ok()) return stats.status();
  prepared.stats = *std::move(stats);
  return prepared;
}

// The frames as sent. Made once `input` has its final address: the source
// keeps a pointer to it. Preloaded before the session exists, so a long
// preload cannot run into the session's idle timeout.
absl::StatusOr<std::unique_ptr<FrameSource>> MakeSource(const StreamSequenceOptions& options,
                                                        const SequenceInput& input) {
  std::unique_ptr<FrameSource> source =
      MakeSequenceFrameSource(&input, options.encoding, options.jpeg_quality);
  if (options.preload_max_bytes <= 0) return source;
  return PreloadFrames(*source, options.preload_max_bytes);
}

// The report of a finished stream; an error for the first rejected frame.
absl::StatusOr<RunReport> ReportOf(const StreamResult& result, const SequenceInput& input,
                                   const std::optional<GroundTruth>& ground_truth,
                                   const EvaluationOptions& evaluation) {
  RunReport report;
  std::vector<double> track_ms, decode_ms;
  for (const PoseRecord& pose : result.poses) {
    if (!pose.error.ok()) {
      // Like run, a frame that could not be used fails the sequence: the
      // trajectory would have a hole and its score would be meaningless.
      return absl::Status(
          pose.error.code(),
          absl::StrCat(result.num_frame_errors, " frame(s) rejected by the server; first: frame ",
                       pose.frame_index, " ('", input.LeftImagePath(pose.source_index),
                       "'): ", pose.error.message()));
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
  report.fps = result.fps;
  report.wall_time_s = result.wall_time_s;
  report.ground_truth = ground_truth;
  report.segment_lengths_m = evaluation.segment_lengths_m;
  if (report.ground_truth.has_value()) {
    absl::StatusOr<EvaluationResult> score = EvaluateTrajectory(
        report.ground_truth->world_from_cam, PosesOf(report.trajectory), evaluation);
    if (!score.ok()) return score.status();
    report.evaluation = *std::move(score);
  }
  return report;
}

}  // namespace

absl::StatusOr<StreamSequenceReport> StreamSequence(const StreamSequenceOptions& options) {
  absl::StatusOr<PreparedSequence> prepared = Prepare(options);
  if (!prepared.ok()) return prepared.status();
  const SequenceInput& input = *prepared->input;
  absl::StatusOr<std::unique_ptr<FrameSource>> source = MakeSource(options, input);
  if (!source.ok()) return source.status();

  std::unique_ptr<VoServiceClient> client = VoServiceClient::Connect(options.channel);
  const std::string label =
      options.label.empty() ? absl::StrCat("vo_client stream ", options.input.dir) : options.label;
  SessionSpec spec = SessionSpecForSequence(input, options.engine, label);
  if (prepared->ground_truth.has_value()) spec.world_from_cam0 = StartPose(prepared->ground_truth);
  absl::StatusOr<CreatedSession> session = client->CreateSession(spec, options.rpc_timeout);
  if (!session.ok()) {
    return absl::Status(session.status().code(),
                        absl::StrCat("CreateSession on ", options.channel.target, ": ",
                                     session.status().message()));
  }
  LOG(INFO) << "stream: session " << session->id << " on " << options.channel.target << ", "
            << input.num_frames() << " frames as " << ToString(options.encoding)
            << (options.stream.rate_hz > 0 ? absl::StrFormat(" at %.1f Hz", options.stream.rate_hz)
                                           : std::string(", as fast as possible"));

  StreamOptions stream = options.stream;
  StatsCsvFile* stats = prepared->stats.get();
  absl::Status stats_status;
  stream.on_pose = [&](const PoseRecord& pose) {
    // With the server's times: its decoding of the frame and Track().
    if (pose.error.ok() && stats != nullptr && stats_status.ok()) {
      stats_status = stats->WriteRow(static_cast<int64_t>(pose.frame_index), pose.result,
                                     pose.server_decode_ms, pose.result.timings.total_ms);
    }
    if (options.stream.on_pose) options.stream.on_pose(pose);
  };
  if (options.on_start) options.on_start(input.num_frames());
  const absl::Duration wait = options.start_at - absl::Now();
  if (wait > absl::ZeroDuration()) absl::SleepFor(wait);
  absl::StatusOr<StreamResult> result = StreamFrames(*client, session->id, **source, stream);
  if (!options.keep_session) {
    if (absl::StatusOr<vo::v1::SessionInfo> closed =
            client->CloseSession(session->id, options.rpc_timeout);
        !closed.ok()) {
      LOG(WARNING) << "CloseSession: " << closed.status();
    }
  }
  if (!result.ok()) return result.status();
  if (stats != nullptr) {
    if (stats_status.ok()) stats_status = stats->Close();
    if (!stats_status.ok()) return stats_status;
  }
  absl::StatusOr<RunReport> report =
      ReportOf(*result, input, prepared->ground_truth, options.evaluation);
  if (!report.ok()) return report.status();
  return StreamSequenceReport{*std::move(report), *std::move(result), session->id};
}

}  // namespace vo::client
