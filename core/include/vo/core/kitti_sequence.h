#ifndef VO_CORE_KITTI_SEQUENCE_H_
#define VO_CORE_KITTI_SEQUENCE_H_

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "vo/core/stereo_odometry.h"
#include "vo/core/stereo_rig.h"

namespace vo {

// A KITTI odometry sequence folder:
//   DIR/image_0/NNNNNN.png, DIR/image_1/NNNNNN.png  (grey pair), or
//   DIR/image_2/..., DIR/image_3/...                (colour pair, read as grey)
//   DIR/calib.txt, DIR/times.txt (seconds, one per line)
//   ground truth, optional: DIR/poses.txt, or (a real KITTI download)
//   DIR/../../poses/NN.txt where DIR is .../sequences/NN.
// Frames are loaded one at a time, so memory does not grow with length.
class KittiSequence {
 public:
  // NotFound names the missing file or folder; InvalidArgument names the file
  // that does not parse (calib.txt, times.txt) or whose size differs from the
  // first left image.
  static absl::StatusOr<KittiSequence> Open(const std::string& dir,
                                            CameraPair camera = CameraPair::kGray);

  const std::string& dir() const { return dir_; }
  CameraPair camera() const { return camera_; }
  int num_frames() const { return static_cast<int>(timestamps_ns_.size()); }
  const StereoRig& rig() const { return rig_; }
  const std::vector<int64_t>& timestamps_ns() const { return timestamps_ns_; }
  // Path of the ground-truth pose file if one was found.
  const std::optional<std::string>& ground_truth_path() const { return gt_path_; }

  std::string LeftImagePath(int index) const;
  std::string RightImagePath(int index) const;

  // Decodes frame `index` as 8-bit grey. InvalidArgument names the file that is
  // corrupt or has the wrong size; NotFound the file that is missing;
  // OutOfRange for a bad index.
  absl::StatusOr<StereoFrame> LoadFrame(int index) const;

 private:
  std::string dir_;
  CameraPair camera_ = CameraPair::kGray;
  StereoRig rig_;
  std::vector<int64_t> timestamps_ns_;
  std::optional<std::string> gt_path_;
};

// Reads a whole file into memory; NotFound / Internal naming the path.
absl::StatusOr<std::string> ReadFileToString(const std::string& path);

// Whether `bytes` start with the 8-byte PNG signature.
bool HasPngSignature(const std::string& bytes);

// Decodes PNG/JPEG bytes to 8-bit grey (colour is converted). InvalidArgument
// for bytes that do not decode, and for any other format before OpenCV sees
// it; `what` names the source in the message.
absl::StatusOr<cv::Mat> DecodeGrayImage(const std::string& bytes, const std::string& what);

}  // namespace vo

#endif  // VO_CORE_KITTI_SEQUENCE_H_
