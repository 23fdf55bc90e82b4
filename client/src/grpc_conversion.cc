#include "vo/client/grpc_conversion.h"

#include <cstring>
#include <opencv2/imgcodecs.hpp>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"

namespace vo::client {
namespace {

namespace v1 = ::vo::v1;

v1::ImageEncoding EncodingToProto(FrameEncoding encoding) {
  switch (encoding) {
    case FrameEncoding::kPng:
      return v1::IMAGE_ENCODING_PNG;
    case FrameEncoding::kRaw:
      return v1::IMAGE_ENCODING_GRAY8;
    case FrameEncoding::kJpeg:
      return v1::IMAGE_ENCODING_JPEG;
  }
  return v1::IMAGE_ENCODING_UNSPECIFIED;
}

}  // namespace

absl::StatusOr<FrameEncoding> ParseFrameEncoding(absl::string_view name) {
  if (name == "png") return FrameEncoding::kPng;
  if (name == "raw" || name == "gray8") return FrameEncoding::kRaw;
  if (name == "jpeg" || name == "jpg") return FrameEncoding::kJpeg;
  return absl::InvalidArgumentError(
      absl::StrCat("unknown encoding '", name, "' (choose png, raw or jpeg)"));
}

absl::string_view ToString(FrameEncoding encoding) {
  switch (encoding) {
    case FrameEncoding::kPng:
      return "png";
    case FrameEncoding::kRaw:
      return "raw";
    case FrameEncoding::kJpeg:
      return "jpeg";
  }
  return "unknown";
}

absl::Status FromGrpcStatus(const grpc::Status& status) {
  if (status.ok()) return absl::OkStatus();
  return absl::Status(static_cast<absl::StatusCode>(status.error_code()), status.error_message());
}

absl::StatusOr<v1::Image> EncodeImage(const cv::Mat& gray, FrameEncoding encoding,
                                      int jpeg_quality) {
  if (gray.empty() || gray.type() != CV_8UC1) {
    return absl::InvalidArgumentError("only non-empty 8-bit grey images can be sent");
  }
  v1::Image image;
  image.set_encoding(EncodingToProto(encoding));
  image.set_width(static_cast<uint32_t>(gray.cols));
  image.set_height(static_cast<uint32_t>(gray.rows));
  if (encoding == FrameEncoding::kRaw) {
    std::string* data = image.mutable_data();
    data->resize(static_cast<size_t>(gray.cols) * gray.rows);
    const cv::Mat packed = gray.isContinuous() ? gray : gray.clone();
    std::memcpy(data->data(), packed.data, data->size());
    return image;
  }
  std::vector<uchar> bytes;
  std::vector<int> params;
  if (encoding == FrameEncoding::kJpeg) params = {cv::IMWRITE_JPEG_QUALITY, jpeg_quality};
  try {
    if (!cv::imencode(encoding == FrameEncoding::kPng ? ".png" : ".jpg", gray, bytes, params)) {
      return absl::InternalError("image encoding failed");
    }
  } catch (const cv::Exception& e) {
    return absl::InternalError(absl::StrCat("image encoding failed: ", e.what()));
  }
  image.set_data(std::string(bytes.begin(), bytes.end()));
  return image;
}

v1::Image EncodedImage(std::string bytes, FrameEncoding encoding) {
  v1::Image image;
  image.set_encoding(EncodingToProto(encoding));
  image.set_data(std::move(bytes));
  return image;
}

absl::StatusOr<v1::Frame> FrameToProto(const StereoFrame& frame, FrameEncoding encoding,
                                       int jpeg_quality) {
  v1::Frame proto;
  proto.set_timestamp_ns(frame.timestamp_ns);
  absl::StatusOr<v1::Image> left = EncodeImage(frame.left, encoding, jpeg_quality);
  if (!left.ok()) return left.status();
  absl::StatusOr<v1::Image> right = EncodeImage(frame.right, encoding, jpeg_quality);
  if (!right.ok()) return right.status();
  *proto.mutable_left() = *std::move(left);
  *proto.mutable_right() = *std::move(right);
  if (!frame.disparity.empty()) {
    if (frame.disparity.type() != CV_32FC1) {
      return absl::InvalidArgumentError("disparity must be CV_32FC1");
    }
    static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__,
                  "disparity maps are little-endian float32 on the wire");
    const cv::Mat packed =
        frame.disparity.isContinuous() ? frame.disparity : frame.disparity.clone();
    v1::DisparityMap* d = proto.mutable_disparity();
    d->set_width(static_cast<uint32_t>(packed.cols));
    d->set_height(static_cast<uint32_t>(packed.rows));
    d->set_data(
        std::string(reinterpret_cast<const char*>(packed.data), packed.total() * sizeof(float)));
  }
  return proto;
}

absl::StatusOr<TrackResult> TrackResultFromProto(const v1::PoseUpdate& update) {
  if (update.has_error()) return FrameErrorFromProto(update);
  TrackResult r;
  r.timestamp_ns = update.timestamp_ns();
  r.state = wire::TrackingStateFromProto(update.state());
  absl::StatusOr<Rigid3d> prev_from_curr =
      wire::Rigid3FromProto(update.prev_from_curr(), "prev_from_curr", wire::Quaternion::kAsSent);
  if (!prev_from_curr.ok()) return prev_from_curr.status();
  absl::StatusOr<Rigid3d> world_from_cam =
      wire::Rigid3FromProto(update.world_from_cam(), "world_from_cam", wire::Quaternion::kAsSent);
  if (!world_from_cam.ok()) return world_from_cam.status();
  r.prev_from_curr = *prev_from_curr;
  r.world_from_cam = *world_from_cam;
  const v1::TrackStats& s = update.stats();
  r.num_features = s.num_features();
  r.num_stereo_matches = s.num_stereo_matches();
  r.num_temporal_matches = s.num_temporal_matches();
  r.num_inliers = s.num_inliers();
  r.reprojection_rmse_px = s.reprojection_rmse_px();
  r.is_keyframe = s.is_keyframe();
  r.message = s.message();
  r.disparity_offset_px = s.disparity_offset_px();
  r.radial_k1 = s.radial_k1();
  const v1::StageTimings& t = update.timings();
  r.timings.pyramid_ms = t.pyramid_ms();
  r.timings.detect_ms = t.detect_ms();
  r.timings.stereo_ms = t.stereo_ms();
  r.timings.temporal_ms = t.temporal_ms();
  r.timings.motion_ms = t.motion_ms();
  r.timings.total_ms = t.total_ms();
  return r;
}

absl::Status FrameErrorFromProto(const v1::PoseUpdate& update) {
  if (!update.has_error()) return absl::OkStatus();
  int code = update.error().code();
  if (code <= 0 || code > 16) code = static_cast<int>(absl::StatusCode::kUnknown);
  return absl::Status(static_cast<absl::StatusCode>(code), update.error().message());
}

}  // namespace vo::client
