#ifndef VO_CLIENT_SEQUENCE_INPUT_H_
#define VO_CLIENT_SEQUENCE_INPUT_H_

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "vo/core/kitti_sequence.h"
#include "vo/core/stereo_odometry.h"
#include "vo/core/stereo_rig.h"

namespace vo::client {

struct SequenceInputOptions {
  // A folder in KITTI odometry layout: image_0/ + image_1/ (or image_2/ +
  // image_3/ for the colour pair) holding NNNNNN.png, times.txt (seconds, one
  // line per frame, which also fixes the frame count), optional poses.txt.
  std::string dir;
  CameraPair camera = CameraPair::kGray;
  // Empty: the images are rectified and DIR/calib.txt (KITTI P0..P3 rows)
  // gives the rig. Otherwise an OpenCV YAML calibration of a raw pair (K1, D1,
  // K2, D2, R, T, image size; see vo::LoadStereoCalibrationYaml): the images
  // are raw, calib.txt is ignored, and every frame is rectified on load.
  std::string calib_path;
};

// The frames the CLI feeds to the engine: a KittiSequence, or the same layout
// with raw images and a YAML calibration. Frames are decoded one at a time, so
// memory does not depend on the sequence length. Cheap to move; LoadFrame is
// const and may be called from a producer thread while another thread reads
// the accessors.
class SequenceInput {
 public:
  // NotFound names the missing folder or file; InvalidArgument names the file
  // that does not parse or whose size does not match the calibration.
  static absl::StatusOr<SequenceInput> Open(const SequenceInputOptions& options);

  const std::string& dir() const { return options_.dir; }
  int num_frames() const { return static_cast<int>(timestamps_ns_.size()); }
  const std::vector<int64_t>& timestamps_ns() const { return timestamps_ns_; }
  // The rectified rig the engine sees.
  const StereoRig& rig() const { return rig_; }
  // Set with --calib: the raw calibration (a server can rectify with it).
  const std::optional<RawStereoCalibration>& raw_calibration() const { return raw_; }
  // DIR/poses.txt, or for a KITTI download dataset/poses/NN.txt.
  const std::optional<std::string>& ground_truth_path() const { return gt_path_; }

  // The image files as stored (raw when rectifying).
  std::string LeftImagePath(int index) const;
  std::string RightImagePath(int index) const;

  // Decodes frame `index` to 8-bit grey and, with a raw calibration, rectifies
  // it. Errors name the file (corrupt, missing, wrong size); OutOfRange for a
  // bad index.
  absl::StatusOr<StereoFrame> LoadFrame(int index) const;

 private:
  SequenceInputOptions options_;
  std::vector<int64_t> timestamps_ns_;
  StereoRig rig_;
  std::optional<std::string> gt_path_;
  std::optional<KittiSequence> kitti_;       // rectified input
  std::optional<RawStereoCalibration> raw_;  // raw input
  std::optional<StereoRectifier> rectifier_;
};

}  // namespace vo::client

#endif  // VO_CLIENT_SEQUENCE_INPUT_H_
