#ifndef VO_CLIENT_REPORT_H_
#define VO_CLIENT_REPORT_H_

#include <cstdint>
#include <cstdio>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "vo/client/json.h"
#include "vo/core/evaluation.h"
#include "vo/core/rigid3.h"
#include "vo/core/stereo_odometry.h"
#include "vo/core/trajectory_io.h"

namespace vo::client {

// Ground truth used to score a run.
struct GroundTruth {
  std::string path;
  std::vector<Rigid3d> world_from_cam;
};

// `explicit_path` (--gt) when set, else `sequence_path` (the sequence's own
// poses.txt) when set, else nullopt (no score). The file must hold at least
// `num_frames` poses so every estimated frame can be scored: InvalidArgument
// naming the file otherwise. Errors of ReadTrajectory pass through.
absl::StatusOr<std::optional<GroundTruth>> LoadGroundTruth(
    const std::string& explicit_path, const std::optional<std::string>& sequence_path,
    int num_frames);

// The pose an estimate starts from: the ground truth's first pose when there
// is one, else identity. On a whole KITTI sequence that is identity; on a clip
// cut from one without re-basing its poses it is not, and starting anywhere
// else would put the estimate, its plot and its unaligned ATE in another
// frame than the ground truth (t_err and r_err do not depend on it).
Rigid3d StartPose(const std::optional<GroundTruth>& ground_truth);

// What a run over a sequence measured; filled by RunSequence (in process) and
// by the streaming client.
struct RunReport {
  int num_frames = 0;       // frames tracked.
  int num_lost_frames = 0;  // of those, state == kLost.
  // Medians over all frames: Track() wall time, and decoding both images of a
  // frame (plus rectification for a raw calibration).
  double median_track_ms = 0.0;
  double median_decode_ms = 0.0;
  // Frames per second of the whole loop, decoding included.
  double fps = 0.0;
  double wall_time_s = 0.0;
  // world_from_cam of every frame, stamped with the frame timestamp.
  Trajectory trajectory;
  std::optional<GroundTruth> ground_truth;
  // Set when ground truth was available.
  std::optional<EvaluationResult> evaluation;
  // The segment lengths the evaluation used.
  std::vector<double> segment_lengths_m;
};

// The score fields of the JSON summaries, in this order: segments, t_err_pct,
// r_err_deg_per_m (null when segments == 0), ate_rmse_m, ate_aligned_rmse_m,
// final_err_m.
void AddEvaluationJson(const EvaluationResult& result, JsonObject* json);
// frames, lost_frames, median_ms_per_frame, median_decode_ms, fps (timings
// rounded to 3 decimals), then the score fields when the report has a score.
JsonObject RunReportJson(const RunReport& report);

// Human-readable, one "name  value" line each, ending in '\n'.
std::string FormatEvaluation(const EvaluationResult& result,
                             const std::vector<double>& segment_lengths_m);
std::string FormatRunReport(const RunReport& report);

// "5,10,15,20" (shortest text of each length).
std::string FormatLengths(const std::vector<double>& lengths_m);

// Per-frame CSV of a run (--stats): a header row, then one row per frame.
// Columns: frame, timestamp_ns, state, num_features, num_stereo_matches,
// num_temporal_matches, num_inliers, reprojection_rmse_px, keyframe,
// decode_ms, track_ms, then the engine's stage timings pyramid_ms, detect_ms,
// stereo_ms, temporal_ms, motion_ms, total_ms, and the self-calibration the
// frame was measured with (SelfCalibrationOptions): disparity_offset_px and
// radial_k1; last dense_ms (dense stereo, appended so the columns before it
// keep their places).
std::string StatsCsvHeader();  // with '\n'
std::string StatsCsvRow(int64_t frame_index, const TrackResult& result, double decode_ms,
                        double track_ms);  // with '\n'

// The --stats file, flushed after every row: a run that fails half-way keeps
// the rows of the frames before.
class StatsCsvFile {
 public:
  // Creates `path` (and missing parent folders) and writes the header.
  static absl::StatusOr<std::unique_ptr<StatsCsvFile>> Open(const std::string& path);
  // Open(path), or null for an empty path (no --stats given).
  static absl::StatusOr<std::unique_ptr<StatsCsvFile>> OpenIfWanted(const std::string& path);
  ~StatsCsvFile();
  StatsCsvFile(const StatsCsvFile&) = delete;
  StatsCsvFile& operator=(const StatsCsvFile&) = delete;

  absl::Status WriteRow(int64_t frame_index, const TrackResult& result, double decode_ms,
                        double track_ms);
  // FailedPrecondition after Close(), like WriteRow.
  absl::Status Close();

 private:
  StatsCsvFile(std::string path, std::FILE* file) : path_(std::move(path)), file_(file) {}
  absl::Status Write(const std::string& text);

  std::string path_;
  std::FILE* file_;  // nullptr once closed
};

// Writes the trajectory (when `output_path` is not empty, in `format`) and
// the plot (when `plot_path` is not empty, against the ground truth if any),
// creating missing parent folders. Returns the paths written, in that order.
absl::StatusOr<std::vector<std::string>> WriteRunOutputs(
    const Trajectory& trajectory, const std::optional<GroundTruth>& ground_truth,
    const std::string& output_path, TrajectoryFormat format, const std::string& plot_path);

// Creates the parent folder of `path` when it is missing.
absl::Status CreateParentFolder(const std::string& path);

// Median of `values` (mean of the middle two for an even count); 0 when empty.
double Median(std::vector<double> values);

}  // namespace vo::client

#endif  // VO_CLIENT_REPORT_H_
