#ifndef VO_SERVER_SRC_PROTO_CONVERSION_H_
#define VO_SERVER_SRC_PROTO_CONVERSION_H_

// The server's side of the wire: frames (checked before and while decoding),
// answers and session listings. The reactors convert here, at the edge;
// sessions work in core types. Everything arriving from the wire is
// validated here: a bad value is InvalidArgument naming the field, never a
// CHECK. Calibration, options, poses and the TrackResult inside an answer
// are converted by vo/wire/, shared with the client.

#include <cstdint>
#include <opencv2/core.hpp>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "types.h"
#include "vo/core/options.h"
#include "vo/core/rigid3.h"
#include "vo/core/stereo_odometry.h"
#include "vo/core/stereo_rig.h"
#include "vo/v1/visual_odometry.pb.h"
#include "vo/wire/core_conversion.h"
#include "vo/wire/track_result_conversion.h"

namespace vo::server {

// --- Frames ----------------------------------------------------------------
// Width and height of PNG or JPEG bytes, read from the header only (so a
// decompression bomb is refused before it is decoded). InvalidArgument when
// the header does not parse.
absl::StatusOr<cv::Size> PeekEncodedImageSize(const std::string& bytes,
                                              vo::v1::ImageEncoding encoding);

// Cheap checks that need no decoding, run on the gRPC thread when the frame
// arrives: encodings set, sizes (declared or from the PNG/JPEG header) equal
// `image_size`, GRAY8 and disparity byte counts.
absl::Status PrecheckFrame(const vo::v1::Frame& frame, cv::Size image_size);

// Decodes both images (and the disparity map) to a core frame of
// `image_size`. Runs the checks of PrecheckFrame again, then decodes.
absl::StatusOr<StereoFrame> DecodeFrame(const vo::v1::Frame& frame, cv::Size image_size);

// The frame as a session takes it: index, time, and DecodeFrame of the
// message, which the returned frame owns.
IncomingFrame IncomingFrameFromProto(vo::v1::Frame frame);

// --- Answers ---------------------------------------------------------------
// A session's answer as sent: the pose, or the frame's error.
vo::v1::PoseUpdate PoseUpdateFromAnswer(const FrameAnswer& answer);
vo::v1::PoseUpdate PoseUpdateFromEntry(const TrajectoryEntry& entry, bool replayed);
// The stored frame an answer without an error carries (the checkpoint
// records keep answers); InvalidArgument for an error or a bad pose.
absl::StatusOr<TrajectoryEntry> EntryFromPoseUpdate(const vo::v1::PoseUpdate& update);
vo::v1::PoseUpdate ErrorPoseUpdate(uint64_t frame_index, int64_t timestamp_ns,
                                   const absl::Status& error);
void SessionInfoToProto(const SessionInfo& info, vo::v1::SessionInfo* proto);

}  // namespace vo::server

#endif  // VO_SERVER_SRC_PROTO_CONVERSION_H_
