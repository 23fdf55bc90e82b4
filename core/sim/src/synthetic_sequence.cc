#include "vo/sim/synthetic_sequence.h"

#include <array>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <memory>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <string>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "synthetic_scene_internal.h"

namespace vo {
namespace {

constexpr double kMaxDurationS = 1e4;
constexpr int kMaxVehicles = 1000;

constexpr std::array<std::pair<SyntheticTrajectory, absl::string_view>, 5> kTrajectoryNames = {{
    {SyntheticTrajectory::kMixed, "mixed"},
    {SyntheticTrajectory::kStraight, "straight"},
    {SyntheticTrajectory::kTurns, "turns"},
    {SyntheticTrajectory::kStop, "stop"},
    {SyntheticTrajectory::kAccelerate, "accelerate"},
}};

absl::Status WriteTextFile(const std::filesystem::path& path, const std::string& text) {
  std::ofstream file(path, std::ios::binary | std::ios::trunc);
  if (!file)
    return absl::InternalError(absl::StrCat("cannot open ", path.string(), " for writing"));
  file << text;
  file.close();
  if (!file) return absl::InternalError(absl::StrCat("failed writing ", path.string()));
  return absl::OkStatus();
}

std::string ProjectionRow(const char* name, const StereoRig& rig, double tx) {
  return absl::StrFormat(
      "%s: %.12e %.12e %.12e %.12e %.12e %.12e %.12e %.12e %.12e %.12e %.12e "
      "%.12e\n",
      name, rig.fx, 0.0, rig.cx, tx, 0.0, rig.fy, rig.cy, 0.0, 0.0, 0.0, 1.0, 0.0);
}

}  // namespace

absl::StatusOr<SyntheticTrajectory> ParseSyntheticTrajectory(absl::string_view name) {
  for (const auto& [value, text] : kTrajectoryNames) {
    if (name == text) return value;
  }
  return absl::InvalidArgumentError(absl::StrCat(
      "unknown synthetic trajectory '", name, "'; expected one of: ", SyntheticTrajectoryNames()));
}

absl::string_view ToString(SyntheticTrajectory t) {
  for (const auto& [value, text] : kTrajectoryNames) {
    if (value == t) return text;
  }
  return "unknown";
}

std::string SyntheticTrajectoryNames() {
  std::string names;
  for (const auto& [value, text] : kTrajectoryNames) {
    if (!names.empty()) names += ", ";
    names += std::string(text);
  }
  return names;
}

absl::Status SyntheticSequenceOptions::Validate() const {
  auto bad = [](absl::string_view field, absl::string_view expectation, double value) {
    return absl::InvalidArgumentError(absl::StrCat("SyntheticSequenceOptions.", field, " must be ",
                                                   expectation, ", got ", value));
  };
  if (num_frames < 1) return bad("num_frames", ">= 1", num_frames);
  if (image_size.width < 64 || image_size.height < 64) {
    return absl::InvalidArgumentError(
        absl::StrCat("SyntheticSequenceOptions.image_size must be at least 64x64, got ",
                     image_size.width, "x", image_size.height));
  }
  if (!(fx > 0.0) || !std::isfinite(fx)) return bad("fx", "> 0 and finite", fx);
  if (!(baseline_m > 0.0) || !std::isfinite(baseline_m)) {
    return bad("baseline_m", "> 0 and finite", baseline_m);
  }
  if (!(frame_rate_hz > 0.0) || !std::isfinite(frame_rate_hz)) {
    return bad("frame_rate_hz", "> 0 and finite", frame_rate_hz);
  }
  if (!(noise_sigma >= 0.0) || !std::isfinite(noise_sigma)) {
    return bad("noise_sigma", ">= 0 and finite", noise_sigma);
  }
  if (!(blur_sigma >= 0.0) || !std::isfinite(blur_sigma)) {
    return bad("blur_sigma", ">= 0 and finite", blur_sigma);
  }
  if (num_vehicles < 0 || num_vehicles > kMaxVehicles) {
    return bad("num_vehicles", absl::StrCat("in [0, ", kMaxVehicles, "]"), num_vehicles);
  }
  if (ToString(trajectory) == "unknown") {
    return bad("trajectory", "one of " + SyntheticTrajectoryNames(), static_cast<int>(trajectory));
  }
  // The scene is laid out along the whole drive up front: bound its length
  // (10^4 s is 100k frames at 10 Hz, up to 150 km of road).
  if (num_frames / frame_rate_hz > kMaxDurationS) {
    return absl::InvalidArgumentError(
        absl::StrCat("SyntheticSequenceOptions.num_frames / frame_rate_hz must be at most ",
                     kMaxDurationS, " s, got ", num_frames, " / ", frame_rate_hz));
  }
  return absl::OkStatus();
}

struct SyntheticWorld::Scene {
  Scene(const SyntheticSequenceOptions& options, synthetic_internal::SyntheticPath path_in)
      : scene(options, path_in.centre_line), path(std::move(path_in)) {}
  synthetic_internal::SyntheticScene scene;
  synthetic_internal::SyntheticPath path;  // for the traffic
};

absl::StatusOr<SyntheticWorld> SyntheticWorld::Create(const SyntheticSequenceOptions& options) {
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  SyntheticWorld world;
  world.options_ = options;
  world.rig_.fx = options.fx;
  world.rig_.fy = options.fx;
  // Pixel centres are at integer coordinates, so the centre of the image is
  // at ((w - 1) / 2, (h - 1) / 2).
  world.rig_.cx = 0.5 * (options.image_size.width - 1);
  world.rig_.cy = 0.5 * (options.image_size.height - 1);
  world.rig_.baseline_m = options.baseline_m;
  world.rig_.image_size = options.image_size;
  synthetic_internal::SyntheticPath path = synthetic_internal::GenerateSyntheticPath(options);
  world.poses_ = path.world_from_cam;
  world.scene_ = std::make_shared<const Scene>(options, std::move(path));
  return world;
}

StereoFrame SyntheticWorld::RenderFrame(int index) const {
  StereoFrame frame;
  if (index < 0 || index >= static_cast<int>(poses_.size())) return frame;
  frame.timestamp_ns = std::llround(index * 1e9 / options_.frame_rate_hz);
  using synthetic_internal::Camera;
  const std::vector<synthetic_internal::MovingBox> traffic =
      synthetic_internal::TrafficAt(options_, scene_->path, index);
  for (const Camera camera : {Camera::kLeft, Camera::kRight}) {
    cv::Mat image = scene_->scene.RenderImage(
        poses_[index], rig_, camera, options_.blur_sigma, options_.noise_sigma,
        synthetic_internal::NoiseSeed(options_.seed, index, camera), traffic);
    (camera == Camera::kLeft ? frame.left : frame.right) = std::move(image);
  }
  return frame;
}

absl::Status WriteSyntheticSequence(const std::string& dir,
                                    const SyntheticSequenceOptions& options) {
  absl::StatusOr<SyntheticWorld> world = SyntheticWorld::Create(options);
  if (!world.ok()) return world.status();
  namespace fs = std::filesystem;
  const fs::path root(dir);
  for (const char* sub : {"image_0", "image_1"}) {
    std::error_code ec;
    fs::create_directories(root / sub, ec);
    if (ec) {
      return absl::InternalError(
          absl::StrCat("cannot create folder ", (root / sub).string(), ": ", ec.message()));
    }
  }
  const StereoRig& rig = world->rig();
  if (absl::Status s =
          WriteTextFile(root / "calib.txt", ProjectionRow("P0", rig, 0.0) +
                                                ProjectionRow("P1", rig, -rig.fx * rig.baseline_m));
      !s.ok()) {
    return s;
  }
  std::string times, poses;
  for (int i = 0; i < options.num_frames; ++i) {
    absl::StrAppendFormat(&times, "%.6e\n", i / options.frame_rate_hz);
    const Eigen::Matrix<double, 3, 4> m = world->world_from_cam()[i].ToMatrix3x4();
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 4; ++c) {
        absl::StrAppendFormat(&poses, "%s%.9e", (r == 0 && c == 0) ? "" : " ", m(r, c));
      }
    }
    poses += '\n';
  }
  if (absl::Status s = WriteTextFile(root / "times.txt", times); !s.ok()) return s;
  if (absl::Status s = WriteTextFile(root / "poses.txt", poses); !s.ok()) return s;
  for (int i = 0; i < options.num_frames; ++i) {
    const StereoFrame frame = world->RenderFrame(i);
    const std::string name = absl::StrFormat("%06d.png", i);
    // PNG encoding is single-threaded: encode the two images side by side.
    const std::array<std::string, 2> paths = {(root / "image_0" / name).string(),
                                              (root / "image_1" / name).string()};
    const std::array<const cv::Mat*, 2> images = {&frame.left, &frame.right};
    std::array<std::string, 2> errors;
    cv::parallel_for_(cv::Range(0, 2), [&](const cv::Range& range) {
      for (int k = range.start; k < range.end; ++k) {
        try {
          if (!cv::imwrite(paths[k], *images[k])) errors[k] = "cannot write " + paths[k];
        } catch (const cv::Exception& e) {
          errors[k] = "cannot write " + paths[k] + ": " + e.what();
        }
      }
    });
    for (const std::string& error : errors) {
      if (!error.empty()) return absl::InternalError(error);
    }
  }
  return absl::OkStatus();
}

}  // namespace vo
