// Heading check: a second opinion on a sequence's ground truth that owes
// nothing to stereo. For each pair of consecutive left images it tracks
// corners with KLT (forward-backward checked) and solves the five-point
// essential matrix with RANSAC, which gives the rotation and the direction of
// travel from one camera alone: no disparity, no baseline, no scale. It then
// prints, per window of frames, the yaw and the lateral/forward ratio of the
// direction of travel for the ground truth, for each estimate given, and for
// the five-point solution. Where the estimates agree with the five-point
// solution and not with the ground truth, the error is in the ground truth.
// Usage:
//   vo_bench_heading --sequence=DIR [--estimates=a.txt,b.txt] [--window=10]
#include <cmath>
#include <cstdio>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>
#include <string>
#include <vector>

#include "absl/flags/flag.h"
#include "absl/flags/parse.h"
#include "absl/strings/str_split.h"
#include "vo/core/kitti_sequence.h"
#include "vo/core/trajectory_io.h"

ABSL_FLAG(std::string, sequence, "", "KITTI-layout sequence folder with ground truth");
ABSL_FLAG(std::string, estimates, "", "comma-separated trajectory files (KITTI or TUM) to compare");
ABSL_FLAG(int, window, 10, "frames per line of the table");
ABSL_FLAG(int, frames, 0, "use only the first N frames (0: all)");

namespace {

constexpr double kDegPerRad = 180.0 / M_PI;

// What one frame-to-frame motion says about heading: the yaw (about the
// camera's y axis, degrees) and the direction of travel, both expressed in
// the earlier camera.
struct Step {
  double yaw_deg = 0.0;
  Eigen::Vector3d direction = Eigen::Vector3d::UnitZ();
};

Step StepOf(const vo::Rigid3d& prev_from_curr) {
  const Eigen::Matrix3d r = prev_from_curr.rotation.toRotationMatrix();
  Step s;
  s.yaw_deg = std::atan2(r(0, 2), r(2, 2)) * kDegPerRad;
  s.direction = prev_from_curr.translation.normalized();
  return s;
}

std::vector<Step> StepsOf(const std::vector<vo::Rigid3d>& world_from_cam) {
  std::vector<Step> steps(world_from_cam.size());
  for (size_t i = 1; i < world_from_cam.size(); ++i) {
    steps[i] = StepOf(world_from_cam[i - 1].Inverse() * world_from_cam[i]);
  }
  return steps;
}

// The five-point step from image a to image b; false when too few corners
// survive (then the step is left out of the window's averages).
bool FivePointStep(const cv::Mat& a, const cv::Mat& b, const cv::Matx33d& k, Step* step) {
  std::vector<cv::Point2f> corners, forward, backward;
  cv::goodFeaturesToTrack(a, corners, 3000, 0.005, 8);
  if (corners.size() < 8) return false;
  std::vector<uint8_t> ok_forward, ok_backward;
  std::vector<float> err;
  const cv::Size window(15, 15);
  cv::calcOpticalFlowPyrLK(a, b, corners, forward, ok_forward, err, window, 4);
  cv::calcOpticalFlowPyrLK(b, a, forward, backward, ok_backward, err, window, 4);
  std::vector<cv::Point2f> from, to;
  for (size_t i = 0; i < corners.size(); ++i) {
    if (ok_forward[i] && ok_backward[i] && cv::norm(backward[i] - corners[i]) < 0.3) {
      from.push_back(corners[i]);
      to.push_back(forward[i]);
    }
  }
  if (from.size() < 8) return false;
  cv::theRNG().state = 20261222;  // RANSAC draws from OpenCV's global RNG
  cv::Mat inliers;
  const cv::Mat e = cv::findEssentialMat(from, to, cv::Mat(k), cv::RANSAC, 0.999, 0.5, inliers);
  if (e.rows != 3 || e.cols != 3) return false;
  cv::Mat r_mat, t_mat;
  if (cv::recoverPose(e, from, to, cv::Mat(k), r_mat, t_mat, inliers) < 8) return false;
  // recoverPose gives curr_from_prev; the table speaks of prev_from_curr.
  Eigen::Matrix3d r;
  Eigen::Vector3d t;
  for (int i = 0; i < 3; ++i) {
    t(i) = t_mat.at<double>(i);
    for (int j = 0; j < 3; ++j) r(i, j) = r_mat.at<double>(i, j);
  }
  const vo::Rigid3d curr_from_prev(Eigen::Quaterniond(r), t);
  *step = StepOf(curr_from_prev.Inverse());
  return true;
}

// Sum of yaw and mean lateral/forward ratio over steps (a, b].
void Summarise(const std::vector<Step>& steps, const std::vector<bool>& valid, int a, int b,
               double* yaw_deg, double* lateral_per_forward) {
  *yaw_deg = 0.0;
  double ratio = 0.0;
  int n = 0;
  for (int i = a + 1; i <= b; ++i) {
    if (!valid[i]) continue;
    *yaw_deg += steps[i].yaw_deg;
    ratio += steps[i].direction.x() / steps[i].direction.z();
    ++n;
  }
  *lateral_per_forward = n > 0 ? ratio / n : std::nan("");
}

int Fail(const std::string& what) {
  std::fprintf(stderr, "error: %s\n", what.c_str());
  return 1;
}

}  // namespace

int main(int argc, char** argv) {
  absl::ParseCommandLine(argc, argv);
  auto seq = vo::KittiSequence::Open(absl::GetFlag(FLAGS_sequence));
  if (!seq.ok()) return Fail(seq.status().ToString());
  if (!seq->ground_truth_path()) return Fail("the sequence has no ground truth");
  auto gt = vo::ReadTrajectory(*seq->ground_truth_path());
  if (!gt.ok()) return Fail(gt.status().ToString());

  int n = std::min<int>(seq->num_frames(), static_cast<int>(gt->size()));
  if (absl::GetFlag(FLAGS_frames) > 0) n = std::min(n, absl::GetFlag(FLAGS_frames));
  const int window = std::max(1, absl::GetFlag(FLAGS_window));

  std::vector<std::string> labels = {"ground truth"};
  std::vector<std::vector<Step>> steps = {StepsOf(vo::PosesOf(*gt))};
  const std::vector<std::string> paths =
      absl::StrSplit(absl::GetFlag(FLAGS_estimates), ',', absl::SkipEmpty());
  for (const std::string& path : paths) {
    auto estimate = vo::ReadTrajectory(path);
    if (!estimate.ok()) return Fail(estimate.status().ToString());
    if (static_cast<int>(estimate->size()) < n) {
      return Fail(path + " has " + std::to_string(estimate->size()) + " poses, the sequence " +
                  std::to_string(n));
    }
    labels.push_back(path);
    steps.push_back(StepsOf(vo::PosesOf(*estimate)));
  }

  const vo::StereoRig& rig = seq->rig();
  const cv::Matx33d k(rig.fx, 0, rig.cx, 0, rig.fy, rig.cy, 0, 0, 1);
  std::vector<Step> five_point(n);
  std::vector<bool> five_point_valid(n, false);
  cv::Mat previous;
  for (int i = 0; i < n; ++i) {
    auto frame = seq->LoadFrame(i);
    if (!frame.ok()) return Fail(frame.status().ToString());
    if (i > 0) five_point_valid[i] = FivePointStep(previous, frame->left, k, &five_point[i]);
    previous = frame->left;
  }
  labels.push_back("five-point (left camera only)");
  steps.push_back(five_point);

  for (size_t j = 0; j < labels.size(); ++j)
    std::printf("column %zu: %s\n", j + 1, labels[j].c_str());
  std::printf("\n%-9s%*s | %*s\n", "frames", static_cast<int>(9 * labels.size()), "yaw deg (sum)",
              static_cast<int>(9 * labels.size()), "lateral/forward (mean)");
  const std::vector<bool> all_valid(n, true);
  for (int a = 0; a + 1 < n; a += window) {
    const int b = std::min(a + window, n - 1);
    std::string yaws, ratios;
    for (size_t j = 0; j < steps.size(); ++j) {
      double yaw, ratio;
      Summarise(steps[j], j + 1 == steps.size() ? five_point_valid : all_valid, a, b, &yaw, &ratio);
      char cell[32];
      std::snprintf(cell, sizeof cell, " %+8.3f", yaw);
      yaws += cell;
      std::snprintf(cell, sizeof cell, " %+8.4f", ratio);
      ratios += cell;
    }
    std::printf("%3d-%-5d %s | %s\n", a, b, yaws.c_str(), ratios.c_str());
  }
  return 0;
}
