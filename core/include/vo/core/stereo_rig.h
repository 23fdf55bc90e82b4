#ifndef VO_CORE_STEREO_RIG_H_
#define VO_CORE_STEREO_RIG_H_

#include <opencv2/core.hpp>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace vo {

// A rectified stereo pair: both cameras share fx, fy, cx, cy; the right camera
// sits baseline_m to the right of the left one (x right, y down, z forward, as
// KITTI). A left pixel (u, v) with disparity d = u - u_right has depth
// z = fx * baseline_m / d.
struct StereoRig {
  double fx = 0.0;
  double fy = 0.0;
  double cx = 0.0;
  double cy = 0.0;
  double baseline_m = 0.0;
  cv::Size image_size;  // width x height of every rectified image, pixels.

  // InvalidArgument naming the bad field: non-finite values, fx or fy <= 0,
  // baseline <= 0, empty image size, principal point far outside the image.
  absl::Status Validate() const;
};

// Which KITTI camera pair a sequence is read from.
enum class CameraPair {
  kGray,   // image_0 / image_1, calibration rows P0 / P1.
  kColor,  // image_2 / image_3, calibration rows P2 / P3 (converted to grey).
};

// Parses a KITTI odometry calib.txt ("P0: 12 numbers" rows). Gray pair:
// baseline = -P1[3] / P1[0]; colour pair: baseline = (P2[3] - P3[3]) / P2[0].
// image_size is not in calib.txt: the caller passes the size of the frames.
// NotFound when the file is missing, InvalidArgument (naming the row) when a
// row is missing, short, or not finite.
absl::StatusOr<StereoRig> LoadKittiCalibration(const std::string& path, CameraPair pair,
                                               cv::Size image_size);
absl::StatusOr<StereoRig> ParseKittiCalibration(const std::string& text, CameraPair pair,
                                                cv::Size image_size);

// Calibration of a raw (unrectified) stereo pair in OpenCV's convention:
// x_right = R * x_left + T, T in metres.
struct RawStereoCalibration {
  cv::Matx33d K1, K2;
  cv::Mat D1, D2;  // distortion, 1x4/5/8/12/14 (CV_64F); empty means none.
  cv::Matx33d R;
  cv::Vec3d T;
  cv::Size image_size;

  absl::Status Validate() const;
};

// Reads an OpenCV FileStorage YAML/XML with keys K1, D1, K2, D2, R, T,
// image_width, image_height (or image_size: [w, h]).
absl::StatusOr<RawStereoCalibration> LoadStereoCalibrationYaml(const std::string& path);

// Rectifies frames of a raw stereo pair (stereoRectify + initUndistortRectifyMap
// once, remap per frame). The rectified rig keeps the input image size.
class StereoRectifier {
 public:
  static absl::StatusOr<StereoRectifier> Create(const RawStereoCalibration& calib);

  const StereoRig& rig() const { return rig_; }

  // Images must be 8-bit grey at calib.image_size. Writes rectified images.
  absl::Status Rectify(const cv::Mat& left_raw, const cv::Mat& right_raw, cv::Mat* left_rectified,
                       cv::Mat* right_rectified) const;

 private:
  StereoRig rig_;
  cv::Mat map_left_x_, map_left_y_, map_right_x_, map_right_y_;
};

}  // namespace vo

#endif  // VO_CORE_STEREO_RIG_H_
