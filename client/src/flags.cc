#include "flags.h"

#include <cstdio>
#include <iostream>

#include "absl/flags/flag.h"
#include "absl/strings/cord.h"
#include "absl/strings/str_cat.h"
#include "vo/sim/synthetic_sequence.h"

ABSL_FLAG(std::string, sequence, "",
          "sequence folder in KITTI odometry layout (image_0/, image_1/, times.txt, "
          "calib.txt, optional poses.txt)");
ABSL_FLAG(std::string, calib, "",
          "OpenCV YAML calibration of a raw (unrectified) stereo pair: K1, D1, "
          "K2, D2, R, "
          "T, image_width, image_height; frames are rectified and calib.txt is "
          "ignored");
ABSL_FLAG(std::string, camera, "gray",
          "camera pair: gray (image_0/image_1) or color (image_2/image_3, read "
          "as grey)");

ABSL_FLAG(std::string, config, "",
          "engine options YAML (every field of vo::StereoOdometryOptions; see "
          "--print_config)");
ABSL_FLAG(std::string, detector, "",
          "feature detector: fast, gftt, orb or sift (overrides --config)");
ABSL_FLAG(std::string, depth, "", "depth source: sparse, bm or sgbm (overrides --config)");
ABSL_FLAG(std::string, temporal, "", "temporal matcher: klt or descriptor (overrides --config)");
ABSL_FLAG(int32_t, num_threads, 0,
          "engine worker threads per Track() call, >= 1; results do not depend on it "
          "(0: from --config or the engine default)");
ABSL_FLAG(int32_t, max_features_per_bucket, 0,
          "features kept per bucketing cell, >= 1 (0: from --config or the "
          "engine default)");
ABSL_FLAG(bool, print_config, false,
          "print the resolved engine options as YAML (a valid --config file) "
          "and exit");

ABSL_FLAG(std::string, gt, "",
          "ground-truth trajectory, KITTI or TUM format (run: default "
          "DIR/poses.txt, or "
          "dataset/poses/NN.txt for dataset/sequences/NN)");
ABSL_FLAG(std::string, estimate, "", "estimated trajectory, KITTI or TUM format");
ABSL_FLAG(std::string, lengths, "",
          "segment lengths in metres for t_err/r_err, comma-separated "
          "(default: the KITTI "
          "devkit's 100,200,...,800; short clips need e.g. 10,20,...,80)");
ABSL_FLAG(std::string, output, "",
          "output path (run/stream: trajectory file; plot: PNG; synth: "
          "sequence folder)");
ABSL_FLAG(std::string, format, "kitti",
          "trajectory file format for --output: kitti (12 numbers per line) or tum "
          "(t tx ty tz qx qy qz qw)");
ABSL_FLAG(std::string, stats, "",
          "per-frame CSV: state, counts, reprojection RMSE, per-stage ms "
          "(header row first)");
ABSL_FLAG(std::string, plot, "", "trajectory plot PNG (top view, with ground truth if any)");
ABSL_FLAG(bool, json, false, "print the summary as one JSON object, the last line of stdout");

ABSL_FLAG(int32_t, frames, vo::SyntheticSequenceOptions().num_frames, "number of frames to render");
ABSL_FLAG(uint64_t, seed, vo::SyntheticSequenceOptions().seed,
          "random seed of the synthetic world and sensor noise");
ABSL_FLAG(std::string, trajectory,
          std::string(vo::ToString(vo::SyntheticSequenceOptions().trajectory)),
          "synthetic trajectory");
ABSL_FLAG(double, frame_rate_hz, vo::SyntheticSequenceOptions().frame_rate_hz,
          "frames per second of the synthetic camera; the drive takes frames / rate seconds, "
          "so more frames at a higher rate render the same drive more densely");
ABSL_FLAG(int32_t, vehicles, vo::SyntheticSequenceOptions().num_vehicles,
          "traffic in the lane left of the path: alternately a truck overtaking the camera and an "
          "oncoming car, one every 3.25 s from 1 s on (0..1000)");

namespace vo::client {

namespace {

// The payload that marks a usage error. Its value is unused; a type URL of
// our own keeps it apart from anything a library attaches.
constexpr absl::string_view kUsagePayload = "type.stereo-vo/vo.client.UsageError";
constexpr absl::string_view kReportedPayload = "type.stereo-vo/vo.client.ReportedFailure";

}  // namespace

absl::Status UsageError(absl::string_view message) {
  absl::Status status = absl::InvalidArgumentError(message);
  status.SetPayload(kUsagePayload, absl::Cord());
  return status;
}

bool IsUsageError(const absl::Status& status) {
  return status.GetPayload(kUsagePayload).has_value();
}

absl::Status ReportedFailure() {
  absl::Status status = absl::UnknownError("reported");
  status.SetPayload(kReportedPayload, absl::Cord());
  return status;
}

int ExitCode(absl::string_view command, const absl::Status& status) {
  if (status.ok()) return kExitOk;
  if (status.GetPayload(kReportedPayload).has_value()) return kExitFailure;
  if (IsUsageError(status)) {
    std::cerr << "vo_client " << command << ": " << status.message() << "\n"
              << "Run 'vo_client " << command << " --help' for its flags.\n";
    return kExitUsage;
  }
  // The code name first ("UNAUTHENTICATED: ..."): for an RPC it is what
  // tells a missing token from a dead server.
  std::cerr << "vo_client " << command << ": error: "
            << (status.code() == absl::StatusCode::kUnknown
                    ? std::string()
                    : absl::StrCat(absl::StatusCodeToString(status.code()), ": "))
            << status.message() << "\n";
  return kExitFailure;
}

absl::Status RequireFlag(absl::string_view name, const std::string& value) {
  if (!value.empty()) return absl::OkStatus();
  return UsageError(absl::StrCat("--", name, " is required"));
}

namespace {

absl::Status FlagError(absl::string_view name, const absl::Status& status) {
  return UsageError(absl::StrCat("--", name, ": ", status.message()));
}

}  // namespace

absl::StatusOr<CameraPair> CameraFromFlags() {
  const std::string camera = absl::GetFlag(FLAGS_camera);
  if (camera == "gray" || camera == "grey") return CameraPair::kGray;
  if (camera == "color" || camera == "colour") return CameraPair::kColor;
  return UsageError(
      absl::StrCat("--camera: unknown camera pair '", camera, "' (choose gray or color)"));
}

absl::StatusOr<TrajectoryFormat> FormatFromFlags() {
  absl::StatusOr<TrajectoryFormat> format = ParseTrajectoryFormat(absl::GetFlag(FLAGS_format));
  if (!format.ok()) return FlagError("format", format.status());
  return format;
}

absl::StatusOr<EvaluationOptions> EvaluationFromFlags() {
  EvaluationOptions options;
  const std::string lengths = absl::GetFlag(FLAGS_lengths);
  if (lengths.empty()) return options;
  absl::StatusOr<std::vector<double>> parsed = ParseSegmentLengths(lengths);
  if (!parsed.ok()) return FlagError("lengths", parsed.status());
  if (parsed->empty()) {
    return UsageError("--lengths: give at least one length");
  }
  options.segment_lengths_m = *std::move(parsed);
  return options;
}

absl::StatusOr<SequenceFlags> SequenceFlagsFromFlags() {
  absl::StatusOr<CameraPair> camera = CameraFromFlags();
  if (!camera.ok()) return camera.status();
  absl::StatusOr<TrajectoryFormat> format = FormatFromFlags();
  if (!format.ok()) return format.status();
  absl::StatusOr<EvaluationOptions> evaluation = EvaluationFromFlags();
  if (!evaluation.ok()) return evaluation.status();
  return SequenceFlags{*camera, *format, *std::move(evaluation)};
}

absl::StatusOr<EngineOptionOverrides> EngineOverridesFromFlags() {
  EngineOptionOverrides overrides;
  if (const std::string v = absl::GetFlag(FLAGS_detector); !v.empty()) {
    absl::StatusOr<DetectorType> detector = ParseDetectorType(v);
    if (!detector.ok()) return FlagError("detector", detector.status());
    overrides.detector = *detector;
  }
  if (const std::string v = absl::GetFlag(FLAGS_depth); !v.empty()) {
    absl::StatusOr<DepthSource> depth = ParseDepthSource(v);
    if (!depth.ok()) return FlagError("depth", depth.status());
    overrides.depth = *depth;
  }
  if (const std::string v = absl::GetFlag(FLAGS_temporal); !v.empty()) {
    absl::StatusOr<TemporalMatcher> matcher = ParseTemporalMatcher(v);
    if (!matcher.ok()) return FlagError("temporal", matcher.status());
    overrides.temporal = *matcher;
  }
  if (const int32_t v = absl::GetFlag(FLAGS_num_threads); v != 0) {
    if (v < 0) return UsageError("--num_threads must be >= 1");
    overrides.num_threads = v;
  }
  if (const int32_t v = absl::GetFlag(FLAGS_max_features_per_bucket); v != 0) {
    if (v < 0) return UsageError("--max_features_per_bucket must be >= 1");
    overrides.max_features_per_bucket = v;
  }
  return overrides;
}

absl::StatusOr<StereoOdometryOptions> EngineOptionsFromFlags(
    const EngineOptionOverrides& overrides) {
  StereoOdometryOptions options;
  if (const std::string path = absl::GetFlag(FLAGS_config); !path.empty()) {
    absl::StatusOr<StereoOdometryOptions> loaded = LoadEngineOptionsYaml(path);
    if (!loaded.ok()) return loaded.status();
    options = *std::move(loaded);
  }
  ApplyEngineOptionOverrides(overrides, &options);
  if (absl::Status s = options.Validate(); !s.ok()) {
    return absl::InvalidArgumentError(
        absl::StrCat("engine options (--config and flags): ", s.message()));
  }
  return options;
}

SequenceInputOptions SequenceInputFromFlags(CameraPair camera) {
  SequenceInputOptions options;
  options.dir = absl::GetFlag(FLAGS_sequence);
  options.calib_path = absl::GetFlag(FLAGS_calib);
  options.camera = camera;
  return options;
}

RunOutputs RunOutputsFromFlags(const SequenceFlags& flags) {
  RunOutputs outputs;
  outputs.output_path = absl::GetFlag(FLAGS_output);
  outputs.format = flags.format;
  outputs.plot_path = absl::GetFlag(FLAGS_plot);
  outputs.json = absl::GetFlag(FLAGS_json);
  return outputs;
}

void PrintJsonLine(const JsonObject& json) {
  std::fflush(stderr);
  std::cout << json.ToString() << std::endl;
}

}  // namespace vo::client
