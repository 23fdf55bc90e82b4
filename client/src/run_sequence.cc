#include "vo/client/run_sequence.h"

#include <chrono>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"

namespace vo::client {
namespace {

using Clock = std::chrono::steady_clock;

double MsSince(Clock::time_point start) {
  return std::chrono::duration<double, std::milli>(Clock::now() - start).count();
}

}  // namespace

absl::StatusOr<RunReport> RunSequence(const RunSequenceOptions& options) {
  absl::StatusOr<SequenceInput> input = SequenceInput::Open(options.input);
  if (!input.ok()) return input.status();
  const int num_frames = input->num_frames();

  RunReport report;
  report.segment_lengths_m = options.evaluation.segment_lengths_m;
  absl::StatusOr<std::optional<GroundTruth>> gt =
      LoadGroundTruth(options.ground_truth_path, input->ground_truth_path(), num_frames);
  if (!gt.ok()) return gt.status();
  report.ground_truth = *std::move(gt);

  absl::StatusOr<std::unique_ptr<StereoOdometry>> engine =
      StereoOdometry::Create(input->rig(), options.engine, StartPose(report.ground_truth));
  if (!engine.ok()) return engine.status();

  absl::StatusOr<std::unique_ptr<StatsCsvFile>> opened =
      StatsCsvFile::OpenIfWanted(options.stats_csv_path);
  if (!opened.ok()) return opened.status();
  const std::unique_ptr<StatsCsvFile> stats = *std::move(opened);

  std::vector<double> decode_ms(num_frames, 0.0);
  std::vector<double> track_ms(num_frames, 0.0);
  report.trajectory.reserve(num_frames);
  const Clock::time_point run_start = Clock::now();
  for (int i = 0; i < num_frames; ++i) {
    const Clock::time_point decode_start = Clock::now();
    absl::StatusOr<StereoFrame> frame = input->LoadFrame(i);
    decode_ms[i] = MsSince(decode_start);
    if (!frame.ok()) {
      return absl::Status(frame.status().code(),
                          absl::StrCat("frame ", i, ": ", frame.status().message()));
    }

    const Clock::time_point track_start = Clock::now();
    absl::StatusOr<TrackResult> result = (*engine)->Track(*frame);
    track_ms[i] = MsSince(track_start);
    if (!result.ok()) {
      return absl::Status(result.status().code(),
                          absl::StrCat("frame ", i, " ('", input->LeftImagePath(i),
                                       "'): ", result.status().message()));
    }
    if (result->state == TrackingState::kLost) ++report.num_lost_frames;
    StampedPose pose;
    pose.timestamp_s = static_cast<double>(result->timestamp_ns) * 1e-9;
    pose.world_from_cam = result->world_from_cam;
    report.trajectory.push_back(pose);

    if (stats != nullptr) {
      if (absl::Status s = stats->WriteRow(i, *result, decode_ms[i], track_ms[i]); !s.ok()) {
        return s;
      }
    }
    if (options.on_frame) {
      FrameProgress progress;
      progress.index = i;
      progress.num_frames = num_frames;
      progress.elapsed_s = MsSince(run_start) * 1e-3;
      progress.decode_ms = decode_ms[i];
      progress.track_ms = track_ms[i];
      progress.result = &*result;
      options.on_frame(progress);
    }
  }
  report.wall_time_s = MsSince(run_start) * 1e-3;
  if (stats != nullptr) {
    if (absl::Status s = stats->Close(); !s.ok()) return s;
  }

  report.num_frames = num_frames;
  report.median_track_ms = Median(track_ms);
  report.median_decode_ms = Median(decode_ms);
  report.fps = report.wall_time_s > 0.0 ? num_frames / report.wall_time_s : 0.0;

  // The evaluator needs two poses; a one-frame run has no score.
  if (report.ground_truth.has_value() && num_frames >= 2) {
    absl::StatusOr<EvaluationResult> evaluation = EvaluateTrajectory(
        report.ground_truth->world_from_cam, PosesOf(report.trajectory), options.evaluation);
    if (!evaluation.ok()) {
      return absl::Status(evaluation.status().code(),
                          absl::StrCat("scoring against '", report.ground_truth->path,
                                       "': ", evaluation.status().message()));
    }
    report.evaluation = *std::move(evaluation);
  }
  return report;
}

}  // namespace vo::client
