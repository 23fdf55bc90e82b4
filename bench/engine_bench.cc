// Engine benchmark: runs StereoOdometry over a KITTI-layout sequence with the
// images decoded up front (so decoding is excluded, as in the peers' figures),
// repeats the run, and prints the median per-stage milliseconds per frame and
// the accuracy. Usage:
//   vo_bench_engine --sequence=DIR [--repeat=3] [--lengths=10,20,...,80]
//                   [--num_threads=2] [--detector=fast] [--depth=sparse]
//                   [--temporal=klt] [--frames=N] [--output=poses.txt]
#include <algorithm>
#include <cstdio>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <vector>

#include "absl/flags/flag.h"
#include "absl/flags/parse.h"
#include "absl/strings/str_format.h"
#include "vo/core/evaluation.h"
#include "vo/core/kitti_sequence.h"
#include "vo/core/stereo_odometry.h"
#include "vo/core/trajectory_io.h"

ABSL_FLAG(std::string, sequence, "", "KITTI-layout sequence folder");
ABSL_FLAG(int, repeat, 3, "number of runs; medians are over all frames of all runs");
ABSL_FLAG(int, frames, 0, "use only the first N frames (0: all)");
ABSL_FLAG(int, stride, 1, "use every Nth frame (simulates N times the speed)");
ABSL_FLAG(std::string, lengths, "10,20,30,40,50,60,70,80", "segment lengths, metres");
ABSL_FLAG(int, num_threads, 2, "engine threads");
ABSL_FLAG(std::string, detector, "fast", "fast|gftt|orb|sift");
ABSL_FLAG(std::string, depth, "sparse", "sparse|bm|sgbm");
ABSL_FLAG(std::string, temporal, "klt", "klt|descriptor");
ABSL_FLAG(std::string, output, "", "write the estimated poses (KITTI format)");
ABSL_FLAG(bool, verbose, false, "print one line per frame");
ABSL_FLAG(int, bucket_w, -1, "override features.bucket_width_px");
ABSL_FLAG(int, bucket_h, -1, "override features.bucket_height_px");
ABSL_FLAG(int, per_bucket, -1, "override features.max_features_per_bucket");
ABSL_FLAG(int, fast_threshold, -1, "override features.fast_threshold");
ABSL_FLAG(double, kf_translation, -1, "override keyframe.min_translation_m");
ABSL_FLAG(double, kf_rotation, -1, "override keyframe.min_rotation_deg");
ABSL_FLAG(double, inlier_px, -1, "override ransac + final inlier thresholds");
ABSL_FLAG(double, huber_px, -1, "override refinement.huber_px");
ABSL_FLAG(int, klt_window, -1, "override temporal.klt_window_px");
ABSL_FLAG(int, klt_iterations, -1, "override temporal.klt_max_iterations");
ABSL_FLAG(int, klt_levels, -1, "override temporal.klt_pyramid_levels");
ABSL_FLAG(double, max_depth_baselines, -1, "override max_depth_baselines");
ABSL_FLAG(double, max_acceleration_mps2, -1, "override max_acceleration_mps2 (0: no limit)");
ABSL_FLAG(double, ratio, -1, "override temporal.ratio (descriptor matching)");
ABSL_FLAG(double, circular_px, -1, "override temporal.max_circular_error_px");
ABSL_FLAG(bool, warped_templates, true,
          "re-track deformed patches from warped templates after KLT's motion "
          "(temporal.warped_templates)");
ABSL_FLAG(double, road_below_camera_m, -1,
          "override temporal.road_below_camera_m (0: no road model in warped re-tracking)");
ABSL_FLAG(double, exposure_jitter, 0.0,
          "robustness: scale both images of each frame by a random gain in [1-x, 1+x] "
          "(auto-exposure), fixed seed");
ABSL_FLAG(double, right_gain, 1.0, "robustness: scale every right image by this gain");
ABSL_FLAG(double, exposure_gain, 1.0,
          "robustness: scale both images of every frame by this gain (< 1: a dim scene, "
          "requantized to 8 bits)");
ABSL_FLAG(double, noise_sigma, 0.0, "robustness: add Gaussian noise of this sigma (grey levels)");
ABSL_FLAG(
    bool, self_calibration, true,
    "estimate the rig's disparity offset online (self_calibration.estimate_disparity_offset)");
ABSL_FLAG(bool, radial_distortion, true,
          "estimate the images' residual radial distortion online "
          "(self_calibration.estimate_radial_distortion)");
ABSL_FLAG(double, self_calibration_prior, -1,
          "override self_calibration.prior_information (the weight of the initial offset, in the "
          "units of one frame's evidence)");
ABSL_FLAG(double, initial_disparity_offset_px, 0.0,
          "self_calibration.initial_disparity_offset_px (the offset used from the first frame)");
ABSL_FLAG(double, blank_below, 0.0,
          "robustness: fill the rows below this fraction of the height (0: none) with flat grey, "
          "as an open road with no texture near the car");
ABSL_FLAG(double, blank_left, 0.0,
          "robustness: fill the columns left of this fraction of the width (0: none) with flat "
          "grey, as a lorry beside the car hiding one side of the view");
ABSL_FLAG(double, right_shift_px, 0.0,
          "robustness: shift every right image right by this many pixels (bilinear), which "
          "lowers every disparity by as much: a rectification error of the rig");

namespace {

double Median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

int Fail(const absl::Status& s) {
  std::fprintf(stderr, "error: %s\n", s.ToString().c_str());
  return 1;
}

// Photometric perturbations for robustness runs. Deterministic: the same
// flags give the same images, so accuracy figures stay reproducible.
void PerturbFrames(double exposure_gain, double exposure_jitter, double right_gain,
                   double noise_sigma, std::vector<vo::StereoFrame>* frames) {
  if (exposure_gain == 1.0 && exposure_jitter == 0.0 && right_gain == 1.0 && noise_sigma == 0.0) {
    return;
  }
  cv::RNG rng(20261214);
  for (vo::StereoFrame& f : *frames) {
    const double gain = exposure_gain * (1.0 + rng.uniform(-exposure_jitter, exposure_jitter));
    for (int side = 0; side < 2; ++side) {
      cv::Mat& image = side == 0 ? f.left : f.right;
      cv::Mat out;
      image.convertTo(out, CV_32F, gain * (side == 1 ? right_gain : 1.0));
      if (noise_sigma > 0.0) {
        cv::Mat noise(out.size(), CV_32F);
        rng.fill(noise, cv::RNG::NORMAL, 0.0, noise_sigma);
        out += noise;
      }
      out.convertTo(image, CV_8U);  // saturates like a real sensor
    }
  }
}

// A miscalibrated rig: the right image content moved by shift_px along the
// rows (a small yaw between the cameras after rectification).
void ShiftRightImages(double shift_px, std::vector<vo::StereoFrame>* frames) {
  if (shift_px == 0.0) return;
  const cv::Matx23d m(1.0, 0.0, shift_px, 0.0, 1.0, 0.0);
  for (vo::StereoFrame& f : *frames) {
    cv::Mat out;
    cv::warpAffine(f.right, out, m, f.right.size(), cv::INTER_LINEAR, cv::BORDER_REPLICATE);
    f.right = out;
  }
}

// Flat grey over part of both images: below a row (an open road with nothing
// near to track) or left of a column (one side of the view hidden).
void Blank(double below, double left, std::vector<vo::StereoFrame>* frames) {
  for (vo::StereoFrame& f : *frames) {
    for (cv::Mat* image : {&f.left, &f.right}) {
      if (below > 0.0)
        image->rowRange(static_cast<int>(below * image->rows), image->rows).setTo(128);
      if (left > 0.0) image->colRange(0, static_cast<int>(left * image->cols)).setTo(128);
    }
  }
}

}  // namespace

int main(int argc, char** argv) {
  absl::ParseCommandLine(argc, argv);
  cv::setNumThreads(1);  // the engine owns its parallelism
  for (const double f : {absl::GetFlag(FLAGS_blank_below), absl::GetFlag(FLAGS_blank_left)}) {
    if (!(f >= 0.0 && f <= 1.0)) {
      return Fail(absl::InvalidArgumentError(
          absl::StrFormat("--blank_below and --blank_left take a fraction in [0, 1], got %g", f)));
    }
  }
  auto seq = vo::KittiSequence::Open(absl::GetFlag(FLAGS_sequence));
  if (!seq.ok()) return Fail(seq.status());
  vo::StereoOdometryOptions options;
  options.num_threads = absl::GetFlag(FLAGS_num_threads);
  auto det = vo::ParseDetectorType(absl::GetFlag(FLAGS_detector));
  auto depth = vo::ParseDepthSource(absl::GetFlag(FLAGS_depth));
  auto temporal = vo::ParseTemporalMatcher(absl::GetFlag(FLAGS_temporal));
  if (!det.ok()) return Fail(det.status());
  if (!depth.ok()) return Fail(depth.status());
  if (!temporal.ok()) return Fail(temporal.status());
  options.features.detector = *det;
  options.depth = *depth;
  options.temporal.matcher = *temporal;
  if (absl::GetFlag(FLAGS_bucket_w) > 0)
    options.features.bucket_width_px = absl::GetFlag(FLAGS_bucket_w);
  if (absl::GetFlag(FLAGS_bucket_h) > 0)
    options.features.bucket_height_px = absl::GetFlag(FLAGS_bucket_h);
  if (absl::GetFlag(FLAGS_per_bucket) > 0)
    options.features.max_features_per_bucket = absl::GetFlag(FLAGS_per_bucket);
  if (absl::GetFlag(FLAGS_fast_threshold) > 0)
    options.features.fast_threshold = absl::GetFlag(FLAGS_fast_threshold);
  if (absl::GetFlag(FLAGS_kf_translation) >= 0)
    options.keyframe.min_translation_m = absl::GetFlag(FLAGS_kf_translation);
  if (absl::GetFlag(FLAGS_kf_rotation) >= 0)
    options.keyframe.min_rotation_deg = absl::GetFlag(FLAGS_kf_rotation);
  if (absl::GetFlag(FLAGS_inlier_px) > 0) {
    options.ransac.inlier_threshold_px = absl::GetFlag(FLAGS_inlier_px);
    options.refinement.final_inlier_threshold_px = absl::GetFlag(FLAGS_inlier_px);
  }
  if (absl::GetFlag(FLAGS_huber_px) > 0)
    options.refinement.huber_px = absl::GetFlag(FLAGS_huber_px);
  if (absl::GetFlag(FLAGS_klt_window) > 0)
    options.temporal.klt_window_px = absl::GetFlag(FLAGS_klt_window);
  if (absl::GetFlag(FLAGS_klt_iterations) > 0)
    options.temporal.klt_max_iterations = absl::GetFlag(FLAGS_klt_iterations);
  if (absl::GetFlag(FLAGS_klt_levels) >= 0)
    options.temporal.klt_pyramid_levels = absl::GetFlag(FLAGS_klt_levels);
  options.self_calibration.estimate_disparity_offset = absl::GetFlag(FLAGS_self_calibration);
  options.self_calibration.estimate_radial_distortion = absl::GetFlag(FLAGS_radial_distortion);
  options.self_calibration.initial_disparity_offset_px =
      absl::GetFlag(FLAGS_initial_disparity_offset_px);
  if (absl::GetFlag(FLAGS_self_calibration_prior) > 0)
    options.self_calibration.prior_information = absl::GetFlag(FLAGS_self_calibration_prior);
  if (absl::GetFlag(FLAGS_max_depth_baselines) > 0)
    options.max_depth_baselines = absl::GetFlag(FLAGS_max_depth_baselines);
  if (absl::GetFlag(FLAGS_max_acceleration_mps2) >= 0)
    options.max_acceleration_mps2 = absl::GetFlag(FLAGS_max_acceleration_mps2);
  if (absl::GetFlag(FLAGS_ratio) > 0) options.temporal.ratio = absl::GetFlag(FLAGS_ratio);
  if (absl::GetFlag(FLAGS_circular_px) > 0)
    options.temporal.max_circular_error_px = absl::GetFlag(FLAGS_circular_px);
  options.temporal.warped_templates = absl::GetFlag(FLAGS_warped_templates);
  if (absl::GetFlag(FLAGS_road_below_camera_m) >= 0)
    options.temporal.road_below_camera_m = absl::GetFlag(FLAGS_road_below_camera_m);
  if (absl::Status s = options.Validate(); !s.ok()) return Fail(s);

  int n = seq->num_frames();
  if (absl::GetFlag(FLAGS_frames) > 0) n = std::min(n, absl::GetFlag(FLAGS_frames));
  std::vector<vo::StereoFrame> frames;
  std::vector<int> frame_ids;
  const int stride = std::max(1, absl::GetFlag(FLAGS_stride));
  for (int i = 0; i < n; i += stride) {
    auto f = seq->LoadFrame(i);
    if (!f.ok()) return Fail(f.status());
    frames.push_back(*f);
    frame_ids.push_back(i);
  }
  n = static_cast<int>(frames.size());
  PerturbFrames(absl::GetFlag(FLAGS_exposure_gain), absl::GetFlag(FLAGS_exposure_jitter),
                absl::GetFlag(FLAGS_right_gain), absl::GetFlag(FLAGS_noise_sigma), &frames);
  ShiftRightImages(absl::GetFlag(FLAGS_right_shift_px), &frames);
  Blank(absl::GetFlag(FLAGS_blank_below), absl::GetFlag(FLAGS_blank_left), &frames);

  // Ground truth, when there is some, is read first: the estimate starts at its
  // first pose (as vo_client run does), so the unaligned ATE and the final
  // error also mean something on a clip whose poses were not re-based.
  std::vector<vo::Rigid3d> all_gt;
  if (seq->ground_truth_path()) {
    auto gt = vo::ReadTrajectory(*seq->ground_truth_path());
    if (!gt.ok()) return Fail(gt.status());
    all_gt = vo::PosesOf(*gt);
  }
  const vo::Rigid3d world_from_cam0 = all_gt.empty() ? vo::Rigid3d() : all_gt.front();

  std::vector<double> total, pyr, det_ms, stereo, temporal_ms, motion;
  std::vector<vo::Rigid3d> poses;
  int lost = 0;
  double last_offset = 0.0, last_k1 = 0.0;
  for (int r = 0; r < absl::GetFlag(FLAGS_repeat); ++r) {
    auto odo = vo::StereoOdometry::Create(seq->rig(), options, world_from_cam0);
    if (!odo.ok()) return Fail(odo.status());
    poses.clear();
    lost = 0;
    for (int i = 0; i < n; ++i) {
      auto res = (*odo)->Track(frames[i]);
      if (!res.ok()) return Fail(res.status());
      poses.push_back(res->world_from_cam);
      if (res->state == vo::TrackingState::kLost) ++lost;
      if (i == 0) continue;  // initialisation is not a tracking frame
      total.push_back(res->timings.total_ms);
      pyr.push_back(res->timings.pyramid_ms);
      det_ms.push_back(res->timings.detect_ms);
      stereo.push_back(res->timings.stereo_ms);
      temporal_ms.push_back(res->timings.temporal_ms);
      motion.push_back(res->timings.motion_ms);
      last_offset = res->disparity_offset_px;
      last_k1 = res->radial_k1;
      if (absl::GetFlag(FLAGS_verbose) && r == 0) {
        const auto& t = res->prev_from_curr.translation;
        std::fprintf(stderr,
                     "%4d %-8s feat %4d stereo %4d temp %4d inl %4d rmse %.2f kf %d "
                     "doff %.3f t=(%.3f %.3f %.3f) %.1f ms %s\n",
                     i, std::string(vo::ToString(res->state)).c_str(), res->num_features,
                     res->num_stereo_matches, res->num_temporal_matches, res->num_inliers,
                     res->reprojection_rmse_px, res->is_keyframe, res->disparity_offset_px, t.x(),
                     t.y(), t.z(), res->timings.total_ms, res->message.c_str());
      }
    }
  }
  std::printf("disparity offset at the end: %.3f px, radial k1 %.4f\n", last_offset, last_k1);
  std::printf(
      "frames %d  lost %d  threads %d  median ms/frame: total %.2f | pyramid %.2f "
      "detect %.2f stereo %.2f temporal %.2f motion %.2f\n",
      n, lost, options.num_threads, Median(total), Median(pyr), Median(det_ms), Median(stereo),
      Median(temporal_ms), Median(motion));

  if (!absl::GetFlag(FLAGS_output).empty()) {
    vo::Trajectory traj;
    for (const auto& p : poses) traj.push_back({0.0, p});
    if (auto s =
            vo::WriteTrajectory(absl::GetFlag(FLAGS_output), traj, vo::TrajectoryFormat::kKitti);
        !s.ok()) {
      return Fail(s);
    }
  }
  if (!all_gt.empty()) {
    auto lengths = vo::ParseSegmentLengths(absl::GetFlag(FLAGS_lengths));
    if (!lengths.ok()) return Fail(lengths.status());
    vo::EvaluationOptions eo;
    eo.segment_lengths_m = *lengths;
    eo.step_frames = std::max(1, 10 / stride);
    std::vector<vo::Rigid3d> gt_poses;
    for (int id : frame_ids) {
      if (id < static_cast<int>(all_gt.size())) gt_poses.push_back(all_gt[id]);
    }
    gt_poses.resize(std::min(gt_poses.size(), poses.size()));
    auto ev = vo::EvaluateTrajectory(gt_poses, poses, eo);
    if (!ev.ok()) return Fail(ev.status());
    std::printf(
        "segments %d  t_err %.4f %%  r_err %.5f deg/m  ATE %.3f m  ATE(aligned) %.3f m  "
        "final %.3f m\n",
        ev->num_segments, ev->t_err_pct.value_or(-1), ev->r_err_deg_per_m.value_or(-1),
        ev->ate_rmse_m, ev->ate_aligned_rmse_m, ev->final_err_m);
  }
  return 0;
}
