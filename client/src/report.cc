#include "vo/client/report.h"

#include <algorithm>
#include <cerrno>
#include <filesystem>
#include <system_error>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "vo/plot/trajectory_plot.h"

namespace vo::client {

absl::StatusOr<std::optional<GroundTruth>> LoadGroundTruth(
    const std::string& explicit_path, const std::optional<std::string>& sequence_path,
    int num_frames) {
  std::string path = explicit_path;
  if (path.empty() && sequence_path.has_value()) path = *sequence_path;
  if (path.empty()) return std::optional<GroundTruth>();
  absl::StatusOr<Trajectory> trajectory = ReadTrajectory(path);
  if (!trajectory.ok()) return trajectory.status();
  if (static_cast<int>(trajectory->size()) < num_frames) {
    return absl::InvalidArgumentError(absl::StrCat("ground truth '", path, "' has ",
                                                   trajectory->size(), " poses, fewer than the ",
                                                   num_frames, " frames to score"));
  }
  GroundTruth gt;
  gt.path = path;
  gt.world_from_cam = PosesOf(*trajectory);
  return std::optional<GroundTruth>(std::move(gt));
}

Rigid3d StartPose(const std::optional<GroundTruth>& ground_truth) {
  if (!ground_truth.has_value() || ground_truth->world_from_cam.empty()) return Rigid3d();
  return ground_truth->world_from_cam.front();
}

void AddEvaluationJson(const EvaluationResult& result, JsonObject* json) {
  json->AddInt("segments", result.num_segments);
  // The optionals are empty exactly when there are no segments; the check on
  // num_segments also keeps a stray value out of a zero-segment report.
  const bool has_segments = result.num_segments > 0;
  json->AddOptionalDouble("t_err_pct", has_segments ? result.t_err_pct : std::nullopt);
  json->AddOptionalDouble("r_err_deg_per_m", has_segments ? result.r_err_deg_per_m : std::nullopt);
  json->AddDouble("ate_rmse_m", result.ate_rmse_m);
  json->AddDouble("ate_aligned_rmse_m", result.ate_aligned_rmse_m);
  json->AddDouble("final_err_m", result.final_err_m);
}

JsonObject RunReportJson(const RunReport& report) {
  JsonObject json;
  json.AddInt("frames", report.num_frames);
  json.AddInt("lost_frames", report.num_lost_frames);
  json.AddRounded("median_ms_per_frame", report.median_track_ms, 3);
  json.AddRounded("median_decode_ms", report.median_decode_ms, 3);
  json.AddRounded("fps", report.fps, 3);
  if (report.evaluation.has_value()) AddEvaluationJson(*report.evaluation, &json);
  return json;
}

std::string FormatLengths(const std::vector<double>& lengths_m) {
  std::string text;
  for (const double length : lengths_m) {
    absl::StrAppend(&text, text.empty() ? "" : ",", JsonNumber(length));
  }
  return text;
}

namespace {

void Line(std::string* out, absl::string_view name, absl::string_view value) {
  absl::StrAppendFormat(out, "%-18s %s\n", name, value);
}

}  // namespace

std::string FormatEvaluation(const EvaluationResult& result,
                             const std::vector<double>& segment_lengths_m) {
  std::string out;
  Line(&out, "frames scored", absl::StrCat(result.num_frames));
  Line(&out, "segments",
       absl::StrFormat("%d (lengths %s m, one start every 10 frames)", result.num_segments,
                       FormatLengths(segment_lengths_m)));
  if (result.num_segments > 0 && result.t_err_pct && result.r_err_deg_per_m) {
    Line(&out, "t_err", absl::StrFormat("%.4f %%", *result.t_err_pct));
    Line(&out, "r_err", absl::StrFormat("%.6f deg/m", *result.r_err_deg_per_m));
  } else {
    Line(&out, "t_err / r_err",
         "n/a: the trajectory is shorter than every segment length (try "
         "shorter --lengths)");
  }
  Line(&out, "ATE RMSE", absl::StrFormat("%.4f m", result.ate_rmse_m));
  Line(&out, "ATE RMSE aligned",
       absl::StrFormat("%.4f m (SE(3) alignment)", result.ate_aligned_rmse_m));
  Line(&out, "final error", absl::StrFormat("%.4f m", result.final_err_m));
  return out;
}

std::string FormatRunReport(const RunReport& report) {
  std::string out;
  Line(&out, "frames", absl::StrFormat("%d (%d lost)", report.num_frames, report.num_lost_frames));
  Line(&out, "engine",
       absl::StrFormat("%.2f ms/frame (median Track() time)", report.median_track_ms));
  Line(&out, "decode",
       absl::StrFormat("%.2f ms/frame (median, both images)", report.median_decode_ms));
  Line(&out, "throughput",
       absl::StrFormat("%.1f fps (%.2f s, decoding included)", report.fps, report.wall_time_s));
  if (report.ground_truth.has_value()) Line(&out, "ground truth", report.ground_truth->path);
  if (report.evaluation.has_value()) {
    absl::StrAppend(&out, FormatEvaluation(*report.evaluation, report.segment_lengths_m));
  } else {
    Line(&out, "score", "none (no ground truth: pass --gt or add poses.txt)");
  }
  return out;
}

std::string StatsCsvHeader() {
  return "frame,timestamp_ns,state,num_features,num_stereo_matches,num_temporal_matches,"
         "num_inliers,reprojection_rmse_px,keyframe,decode_ms,track_ms,pyramid_ms,detect_ms,"
         "stereo_ms,temporal_ms,motion_ms,total_ms,disparity_offset_px,radial_k1,dense_ms\n";
}

std::string StatsCsvRow(int64_t frame_index, const TrackResult& r, double decode_ms,
                        double track_ms) {
  const StageTimings& t = r.timings;
  return absl::StrFormat(
      "%d,%d,%s,%d,%d,%d,%d,%.4f,%d,%.3f,%.3f,%.3f,%.3f,%.3f,%.3f,%.3f,%.3f,%.4f,%.6f,%.3f\n",
      frame_index, r.timestamp_ns, ToString(r.state), r.num_features, r.num_stereo_matches,
      r.num_temporal_matches, r.num_inliers, r.reprojection_rmse_px, r.is_keyframe ? 1 : 0,
      decode_ms, track_ms, t.pyramid_ms, t.detect_ms, t.stereo_ms, t.temporal_ms, t.motion_ms,
      t.total_ms, r.disparity_offset_px, r.radial_k1, t.dense_ms);
}

absl::StatusOr<std::unique_ptr<StatsCsvFile>> StatsCsvFile::Open(const std::string& path) {
  if (absl::Status s = CreateParentFolder(path); !s.ok()) return s;
  std::FILE* file = std::fopen(path.c_str(), "w");
  if (file == nullptr) {
    return absl::ErrnoToStatus(errno, absl::StrCat("could not create '", path, "'"));
  }
  auto stats = std::unique_ptr<StatsCsvFile>(new StatsCsvFile(path, file));
  if (absl::Status s = stats->Write(StatsCsvHeader()); !s.ok()) return s;
  return stats;
}

absl::StatusOr<std::unique_ptr<StatsCsvFile>> StatsCsvFile::OpenIfWanted(const std::string& path) {
  if (path.empty()) return std::unique_ptr<StatsCsvFile>();
  return Open(path);
}

StatsCsvFile::~StatsCsvFile() {
  if (file_ != nullptr) std::fclose(file_);
}

absl::Status StatsCsvFile::WriteRow(int64_t frame_index, const TrackResult& result,
                                    double decode_ms, double track_ms) {
  return Write(StatsCsvRow(frame_index, result, decode_ms, track_ms));
}

absl::Status StatsCsvFile::Write(const std::string& text) {
  if (file_ == nullptr) {
    return absl::FailedPreconditionError(absl::StrCat("'", path_, "' is already closed"));
  }
  if (std::fwrite(text.data(), 1, text.size(), file_) != text.size() || std::fflush(file_) != 0) {
    return absl::ErrnoToStatus(errno, absl::StrCat("could not write '", path_, "'"));
  }
  return absl::OkStatus();
}

absl::Status StatsCsvFile::Close() {
  if (file_ == nullptr) {
    return absl::FailedPreconditionError(absl::StrCat("'", path_, "' is already closed"));
  }
  std::FILE* file = file_;
  file_ = nullptr;
  if (std::fclose(file) != 0) {
    return absl::ErrnoToStatus(errno, absl::StrCat("could not close '", path_, "'"));
  }
  return absl::OkStatus();
}

absl::Status CreateParentFolder(const std::string& path) {
  const std::filesystem::path parent = std::filesystem::path(path).parent_path();
  if (parent.empty()) return absl::OkStatus();
  std::error_code ec;
  if (std::filesystem::is_directory(parent, ec)) return absl::OkStatus();
  std::filesystem::create_directories(parent, ec);
  if (ec) {
    return absl::PermissionDeniedError(
        absl::StrCat("could not create folder '", parent.string(), "': ", ec.message()));
  }
  return absl::OkStatus();
}

absl::StatusOr<std::vector<std::string>> WriteRunOutputs(
    const Trajectory& trajectory, const std::optional<GroundTruth>& ground_truth,
    const std::string& output_path, TrajectoryFormat format, const std::string& plot_path) {
  std::vector<std::string> written;
  if (!output_path.empty()) {
    if (absl::Status s = CreateParentFolder(output_path); !s.ok()) return s;
    if (absl::Status s = WriteTrajectory(output_path, trajectory, format); !s.ok()) return s;
    written.push_back(output_path);
  }
  if (!plot_path.empty()) {
    if (absl::Status s = CreateParentFolder(plot_path); !s.ok()) return s;
    std::vector<Rigid3d> gt;
    if (ground_truth.has_value()) {
      // Plot the part of the ground truth the estimate covers.
      gt.assign(ground_truth->world_from_cam.begin(),
                ground_truth->world_from_cam.begin() +
                    std::min(ground_truth->world_from_cam.size(), trajectory.size()));
    }
    if (absl::Status s = WriteTrajectoryPlot(plot_path, PosesOf(trajectory), gt); !s.ok()) {
      return s;
    }
    written.push_back(plot_path);
  }
  return written;
}

double Median(std::vector<double> values) {
  if (values.empty()) return 0.0;
  const size_t mid = values.size() / 2;
  std::nth_element(values.begin(), values.begin() + mid, values.end());
  const double upper = values[mid];
  if (values.size() % 2 == 1) return upper;
  const double lower = *std::max_element(values.begin(), values.begin() + mid);
  return 0.5 * (lower + upper);
}

}  // namespace vo::client
