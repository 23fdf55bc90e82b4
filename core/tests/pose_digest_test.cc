// The engine's results, frame for frame, against committed digests: the
// safety net for refactors, which must change no result. Each run hashes
// every frame's state, counts, self-calibration values and the bits of its
// accumulated pose; core/tests/data/pose_digests.txt holds the expected
// hashes.
//
// After a change that is meant to move results, regenerate the file with
//   VO_UPDATE_POSE_DIGESTS=1 build/tests/core_pose_digest_test
// and say in the commit what moved and why.
//
// OpenCV picks SIMD kernels at run time, so another processor may round a
// few floats differently: the file records the processor it was made on, and
// a mismatch on another processor is reported as a skip that says so.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <functional>
#include <map>
#include <opencv2/core.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "absl/strings/str_format.h"
#include "test_support.h"
#include "vo/core/kitti_sequence.h"
#include "vo/core/stereo_odometry.h"
#include "vo/sim/synthetic_sequence.h"

namespace vo {
namespace {

// FNV-1a over the bytes of the values fed to it.
class Digest {
 public:
  template <typename T>
  void Add(const T& value) {
    unsigned char bytes[sizeof(T)];
    std::memcpy(bytes, &value, sizeof(T));
    for (unsigned char b : bytes) hash_ = (hash_ ^ b) * 1099511628211ull;
  }
  void Add(const Rigid3d& pose) {
    Add(pose.rotation.w());
    Add(pose.rotation.x());
    Add(pose.rotation.y());
    Add(pose.rotation.z());
    for (int i = 0; i < 3; ++i) Add(pose.translation[i]);
  }
  void Add(const TrackResult& r) {
    Add(static_cast<int>(r.state));
    Add(r.world_from_cam);
    Add(r.prev_from_curr);
    Add(r.num_features);
    Add(r.num_stereo_matches);
    Add(r.num_temporal_matches);
    Add(r.num_inliers);
    Add(r.reprojection_rmse_px);
    Add(r.disparity_offset_px);
    Add(r.radial_k1);
    Add(r.is_keyframe);
  }
  std::string Hex() const { return absl::StrFormat("%016x", hash_); }

 private:
  uint64_t hash_ = 14695981039346656037ull;
};

// The processor model and feature flags, which decide OpenCV's kernels.
std::string ProcessorId() {
  std::ifstream in("/proc/cpuinfo");
  std::string line, model, flags;
  while (std::getline(in, line) && (model.empty() || flags.empty())) {
    const auto value = [&] { return line.substr(line.find(':') + 2); };
    if (model.empty() && line.rfind("model name", 0) == 0) model = value();
    if (flags.empty() && line.rfind("flags", 0) == 0) flags = value();
  }
  Digest d;
  for (char c : flags) d.Add(c);
  return model + " / flags " + d.Hex();
}

std::string DigestsPath() {
  return std::string(VO_SOURCE_DIR) + "/core/tests/data/pose_digests.txt";
}

struct Expected {
  std::string processor;
  std::map<std::string, std::string> digests;  // run name -> hex digest
};

Expected ReadExpected() {
  Expected e;
  std::ifstream in(DigestsPath());
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind("# processor: ", 0) == 0) e.processor = line.substr(13);
    if (line.empty() || line[0] == '#') continue;
    std::istringstream fields(line);
    std::string name, hex;
    fields >> name >> hex;
    e.digests[name] = hex;
  }
  return e;
}

// One engine run over frames produced by `frame_at(0..num_frames-1)`.
struct DigestRun {
  std::string name;
  int num_frames = 0;
  std::function<StereoFrame(int)> frame_at;
  StereoRig rig;
  StereoOdometryOptions options;
};

struct Outcome {
  std::string digest;
  int num_lost = 0;
  Rigid3d last_pose;
};

Outcome Execute(const DigestRun& run) {
  auto odometry = StereoOdometry::Create(run.rig, run.options);
  EXPECT_TRUE(odometry.ok()) << run.name << ": " << odometry.status();
  Outcome out;
  if (!odometry.ok()) return out;
  Digest digest;
  for (int i = 0; i < run.num_frames; ++i) {
    auto r = (*odometry)->Track(run.frame_at(i));
    EXPECT_TRUE(r.ok()) << run.name << " frame " << i << ": " << r.status();
    if (!r.ok()) return out;
    digest.Add(*r);
    if (r->state == TrackingState::kLost) ++out.num_lost;
    out.last_pose = r->world_from_cam;
  }
  out.digest = digest.Hex();
  return out;
}

// Every `stride`-th frame of a KITTI-layout folder, decoded up front.
std::vector<DigestRun> KittiRuns(const std::string& tag, const std::string& dir,
                                 std::initializer_list<int> strides) {
  auto seq = KittiSequence::Open(dir);
  EXPECT_TRUE(seq.ok()) << seq.status();
  if (!seq.ok()) return {};
  auto frames = std::make_shared<std::vector<StereoFrame>>();
  for (int i = 0; i < seq->num_frames(); ++i) {
    auto f = seq->LoadFrame(i);
    EXPECT_TRUE(f.ok()) << f.status();
    if (!f.ok()) return {};
    frames->push_back(*f);
  }
  std::vector<DigestRun> runs;
  for (int stride : strides) {
    DigestRun run;
    run.name = absl::StrFormat("%s_stride%d", tag, stride);
    run.num_frames = (static_cast<int>(frames->size()) + stride - 1) / stride;
    run.frame_at = [frames, stride](int i) { return (*frames)[i * stride]; };
    run.rig = seq->rig();
    runs.push_back(run);
  }
  return runs;
}

// Compares (or, with VO_UPDATE_POSE_DIGESTS=1, records) the runs' digests.
void CheckRuns(const std::vector<DigestRun>& runs) {
  const Expected expected = ReadExpected();
  const bool update = std::getenv("VO_UPDATE_POSE_DIGESTS") != nullptr;
  const std::string processor = ProcessorId();
  std::vector<std::string> mismatches;
  std::map<std::string, std::string> updated = expected.digests;
  for (const DigestRun& run : runs) {
    const Outcome out = Execute(run);
    updated[run.name] = out.digest;
    const auto it = expected.digests.find(run.name);
    const std::string want = it == expected.digests.end() ? "(none)" : it->second;
    std::printf("%-28s %s lost %d last t = (%.3f, %.3f, %.3f)\n", run.name.c_str(),
                out.digest.c_str(), out.num_lost, out.last_pose.translation.x(),
                out.last_pose.translation.y(), out.last_pose.translation.z());
    if (out.digest != want) {
      mismatches.push_back(absl::StrFormat("%s: %s, expected %s", run.name, out.digest, want));
    }
  }
  if (update) {
    std::ofstream file(DigestsPath());
    file << "# FNV-1a digests of every frame's TrackResult (core/tests/pose_digest_test.cc).\n"
         << "# processor: " << processor << "\n";
    for (const auto& [name, hex] : updated) file << name << " " << hex << "\n";
    return;
  }
  if (mismatches.empty()) return;
  std::string all;
  for (const std::string& m : mismatches) all += "\n  " + m;
  if (!expected.processor.empty() && expected.processor != processor) {
    GTEST_SKIP() << "digests differ on this processor (" << processor << "), recorded on "
                 << expected.processor << ":" << all;
  }
  ADD_FAILURE() << "the engine's results changed:" << all;
}

TEST(PoseDigest, BundledClipInEveryFrontEnd) {
  std::vector<DigestRun> runs;
  for (DigestRun run : KittiRuns("bundled", testing::RepoDataDir("kitti00_sample"), {1, 3})) {
    runs.push_back(run);
    DigestRun one_thread = run;
    one_thread.name += "_1thread";
    one_thread.options.num_threads = 1;
    runs.push_back(one_thread);
    DigestRun descriptors = run;
    descriptors.name += "_orb";
    descriptors.options.features.detector = DetectorType::kOrb;
    descriptors.options.temporal.matcher = TemporalMatcher::kDescriptor;
    runs.push_back(descriptors);
    DigestRun bm = run;
    bm.name += "_bm";
    bm.options.depth = DepthSource::kStereoBm;
    runs.push_back(bm);
  }
  CheckRuns(runs);
}

TEST(PoseDigest, SharedKittiClipsAtStridesOneToFive) {
  std::vector<DigestRun> runs;
  for (const auto& [tag, name] :
       {std::pair<std::string, std::string>{"seq00", "kitti_seq00_0000-0099"},
        {"seq05", "kitti_seq05_0100-0159"}}) {
    const auto dir = testing::SharedDataDir(name);
    if (!dir) GTEST_SKIP() << "needs ../shared/data/" << name << " (not on this machine)";
    for (const DigestRun& run : KittiRuns(tag, *dir, {1, 2, 3, 4, 5, 6, 8})) runs.push_back(run);
  }
  // The descriptor front end at speed, where its window and its retries act.
  const auto seq05 = testing::SharedDataDir("kitti_seq05_0100-0159");
  for (DigestRun run : KittiRuns("seq05_orb", *seq05, {3})) {
    run.options.features.detector = DetectorType::kOrb;
    run.options.temporal.matcher = TemporalMatcher::kDescriptor;
    runs.push_back(run);
  }
  CheckRuns(runs);
}

// Synthetic drives with exact motion: turns and stops at 1x and 4x, traffic
// (moving objects the prediction must win against) and a run of flat frames
// (lost frames and recovery).
TEST(PoseDigest, SyntheticDrives) {
  std::vector<DigestRun> runs;
  const auto add_drive = [&](const std::string& tag, SyntheticSequenceOptions o,
                             std::initializer_list<int> strides,
                             std::function<void(int, StereoFrame*)> edit = nullptr) {
    auto world = SyntheticWorld::Create(o);
    ASSERT_TRUE(world.ok()) << world.status();
    auto frames = std::make_shared<std::vector<StereoFrame>>();
    for (int i = 0; i < o.num_frames; ++i) {
      frames->push_back(world->RenderFrame(i));
      if (edit) edit(i, &frames->back());
    }
    for (int stride : strides) {
      DigestRun run;
      run.name = absl::StrFormat("synthetic_%s_stride%d", tag, stride);
      run.num_frames = (o.num_frames + stride - 1) / stride;
      run.frame_at = [frames, stride](int i) { return (*frames)[i * stride]; };
      run.rig = world->rig();
      runs.push_back(run);
    }
  };
  SyntheticSequenceOptions turns;
  turns.num_frames = 80;
  turns.trajectory = SyntheticTrajectory::kTurns;
  add_drive("turns", turns, {1, 4, 6, 8});
  SyntheticSequenceOptions mixed;
  mixed.num_frames = 60;
  mixed.trajectory = SyntheticTrajectory::kMixed;
  mixed.num_vehicles = 4;
  add_drive("mixed_traffic", mixed, {1});
  SyntheticSequenceOptions straight;
  straight.num_frames = 40;
  straight.trajectory = SyntheticTrajectory::kStraight;
  add_drive("straight_flat_frames", straight, {1}, [](int i, StereoFrame* f) {
    if (i >= 15 && i < 19) {
      f->left = cv::Mat(f->left.size(), CV_8UC1, cv::Scalar(128));
      f->right = cv::Mat(f->right.size(), CV_8UC1, cv::Scalar(128));
    }
  });
  CheckRuns(runs);
}

// A stopped car while a lorry side (a textured plane 7 m away, 4 m/s)
// crosses most of the view: the acceleration limit keeps the car still.
// Warped re-tracking off, as it alone would keep the car still too.
TEST(PoseDigest, StoppedCarWithACrossingLorry) {
  SyntheticSequenceOptions o;
  o.num_frames = 110;
  o.seed = 3;
  o.trajectory = SyntheticTrajectory::kStop;
  auto world = SyntheticWorld::Create(o);
  ASSERT_TRUE(world.ok()) << world.status();
  const std::vector<Rigid3d>& gt = world->world_from_cam();
  int stop_begin = 1;
  while (stop_begin < o.num_frames &&
         (gt[stop_begin].translation - gt[stop_begin - 1].translation).norm() >= 1e-9) {
    ++stop_begin;
  }
  ASSERT_LT(stop_begin + 30, o.num_frames);
  const StereoRig& rig = world->rig();
  const cv::Mat side = testing::NoiseTexture(rig.image_size.width * 7 / 10,
                                             rig.image_size.height * 3 / 4, 17, {40, 10, 3});
  const int disparity = static_cast<int>(std::lround(rig.fx * rig.baseline_m / 7.0));
  const double step_px = 4.0 / o.frame_rate_hz * rig.fx / 7.0;
  const auto paste = [&](int x, cv::Mat* image) {
    const cv::Rect target = cv::Rect(x, rig.image_size.height / 8, side.cols, side.rows) &
                            cv::Rect(0, 0, image->cols, image->rows);
    if (target.empty()) return;
    side(cv::Rect(target.x - x, target.y - rig.image_size.height / 8, target.width, target.height))
        .copyTo((*image)(target));
  };
  auto frames = std::make_shared<std::vector<StereoFrame>>();
  for (int i = stop_begin - 12; i < stop_begin + 30; ++i) {
    StereoFrame f = world->RenderFrame(i);
    const int k = i - (stop_begin + 3);
    if (k >= 0) {
      const int x = static_cast<int>(std::lround(-side.cols + k * step_px));
      paste(x, &f.left);
      paste(x - disparity, &f.right);
    }
    frames->push_back(f);
  }
  DigestRun run;
  run.name = "synthetic_stop_crossing_lorry";
  run.num_frames = static_cast<int>(frames->size());
  run.frame_at = [frames](int i) { return (*frames)[i]; };
  run.rig = rig;
  run.options.temporal.warped_templates = false;
  CheckRuns({run});
}

}  // namespace
}  // namespace vo
