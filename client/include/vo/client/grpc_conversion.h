#ifndef VO_CLIENT_GRPC_CONVERSION_H_
#define VO_CLIENT_GRPC_CONVERSION_H_

// The client's side of the wire: image encodings, and where a gRPC status
// becomes an absl::Status. Calibration, options, poses and answers are
// converted by vo/wire/ (core_conversion.h, track_result_conversion.h),
// shared with the server.

#include <grpcpp/support/status.h>

#include <opencv2/core.hpp>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "vo/core/options.h"
#include "vo/core/rigid3.h"
#include "vo/core/stereo_odometry.h"
#include "vo/core/stereo_rig.h"
#include "vo/v1/visual_odometry.pb.h"
#include "vo/wire/core_conversion.h"
#include "vo/wire/track_result_conversion.h"

namespace vo::client {

// Image encodings on the wire (vo.v1.ImageEncoding).
enum class FrameEncoding {
  kPng,   // lossless; KITTI files are sent as stored, without re-encoding
  kRaw,   // GRAY8 pixels: no decode on the server, ~2.5x the bytes of PNG
  kJpeg,  // lossy: poses differ slightly from an in-process run
};
// "png", "raw", "jpeg"; InvalidArgument naming the choices otherwise.
absl::StatusOr<FrameEncoding> ParseFrameEncoding(absl::string_view name);
absl::string_view ToString(FrameEncoding encoding);

// Same code numbering (google.rpc.Code); the message is kept.
absl::Status FromGrpcStatus(const grpc::Status& status);

// An 8-bit grey image as a wire image. PNG and JPEG are encoded here
// (jpeg_quality 1..100); InvalidArgument for a non-CV_8UC1 image.
absl::StatusOr<vo::v1::Image> EncodeImage(const cv::Mat& gray, FrameEncoding encoding,
                                          int jpeg_quality);
// Already encoded PNG/JPEG bytes (e.g. a KITTI file as stored).
vo::v1::Image EncodedImage(std::string bytes, FrameEncoding encoding);

}  // namespace vo::client

#endif  // VO_CLIENT_GRPC_CONVERSION_H_
