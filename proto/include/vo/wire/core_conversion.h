#ifndef VO_WIRE_CORE_CONVERSION_H_
#define VO_WIRE_CORE_CONVERSION_H_

// Conversions between the vo.v1 messages and the core types that both ends of
// the wire need: calibration, engine options, poses, tracking state. One copy
// for the server and the client, so the two cannot drift apart. Messages
// from the wire are validated here: a bad value is InvalidArgument naming
// the field, never a crash. (Frames, answers and session listings are one
// side's business and live in server/ or client/.)

#include <cstdint>
#include <opencv2/core.hpp>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "vo/core/options.h"
#include "vo/core/rigid3.h"
#include "vo/core/stereo_odometry.h"
#include "vo/core/stereo_rig.h"
#include "vo/v1/visual_odometry.pb.h"

namespace vo::wire {

// --- Calibration -----------------------------------------------------------
// An image size from the wire (a calibration, an image header):
// InvalidArgument naming `what` when a side is 0 or above 2^20.
absl::StatusOr<cv::Size> SizeFromProto(uint32_t width, uint32_t height, absl::string_view what);
void RigToProto(const StereoRig& rig, vo::v1::RectifiedCalibration* proto);
// Validated like StereoRig::Validate; the error names calibration.rectified.
absl::StatusOr<StereoRig> RigFromProto(const vo::v1::RectifiedCalibration& proto);
void RawCalibrationToProto(const RawStereoCalibration& calib, vo::v1::RawCalibration* proto);
absl::StatusOr<RawStereoCalibration> RawCalibrationFromProto(const vo::v1::RawCalibration& proto);

// --- Options ---------------------------------------------------------------
// Every field set (the "resolved options" of CreateSession, and what a
// client sends to get exactly its own options).
void OptionsToProto(const StereoOdometryOptions& options, vo::v1::OdometryOptions* proto);
// Overwrites the fields of `options` that `proto` sets; unset fields keep
// their value. InvalidArgument for an enum value this build does not know.
// The result still has to pass StereoOdometryOptions::Validate().
absl::Status ApplyOptionsProto(const vo::v1::OdometryOptions& proto,
                               StereoOdometryOptions* options);

// --- Geometry --------------------------------------------------------------
void Rigid3ToProto(const Rigid3d& pose, vo::v1::Rigid3* proto);
enum class Quaternion {
  // Normalised on the way in: for poses a user typed or computed.
  kNormalize,
  // Taken bit for bit: for poses the server computed and sent, so that a
  // streamed trajectory is byte-identical to an in-process one.
  kAsSent,
};
// InvalidArgument (naming `what`) for a non-finite value or a zero
// quaternion. An unset rotation is identity.
absl::StatusOr<Rigid3d> Rigid3FromProto(const vo::v1::Rigid3& proto, absl::string_view what,
                                        Quaternion quaternion = Quaternion::kNormalize);

vo::v1::TrackingState TrackingStateToProto(TrackingState state);
// Unknown values read as kLost: a newer server's state is not a tracked pose.
TrackingState TrackingStateFromProto(vo::v1::TrackingState state);

}  // namespace vo::wire

#endif  // VO_WIRE_CORE_CONVERSION_H_
