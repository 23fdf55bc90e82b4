#include "proto_conversion.h"

#include <cmath>
#include <cstring>
#include <opencv2/core.hpp>
#include <string>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "status_conversion.h"
#include "vo/core/kitti_sequence.h"

namespace vo::server {
namespace {

namespace v1 = ::vo::v1;

std::string SizeText(cv::Size size) { return absl::StrCat(size.width, "x", size.height); }

// --- images ----------------------------------------------------------------

uint32_t ReadBigEndian32(const unsigned char* p) {
  return (uint32_t{p[0]} << 24) | (uint32_t{p[1]} << 16) | (uint32_t{p[2]} << 8) | uint32_t{p[3]};
}

absl::StatusOr<cv::Size> PeekPngSize(const std::string& bytes) {
  const auto* p = reinterpret_cast<const unsigned char*>(bytes.data());
  // Signature, then the IHDR chunk: length (4), "IHDR", width (4), height (4).
  if (bytes.size() < 24 || !HasPngSignature(bytes) || std::memcmp(p + 12, "IHDR", 4) != 0) {
    return absl::InvalidArgumentError("not a PNG file (bad signature or IHDR)");
  }
  const uint32_t width = ReadBigEndian32(p + 16);
  const uint32_t height = ReadBigEndian32(p + 20);
  return wire::SizeFromProto(width, height, "PNG header");
}

absl::StatusOr<cv::Size> PeekJpegSize(const std::string& bytes) {
  const auto* p = reinterpret_cast<const unsigned char*>(bytes.data());
  const size_t n = bytes.size();
  if (n < 4 || p[0] != 0xff || p[1] != 0xd8) {
    return absl::InvalidArgumentError("not a JPEG file (no SOI marker)");
  }
  size_t i = 2;
  while (i + 4 <= n) {
    if (p[i] != 0xff) return absl::InvalidArgumentError("corrupt JPEG marker structure");
    while (i < n && p[i] == 0xff) ++i;  // fill bytes
    if (i >= n) break;
    const unsigned char marker = p[i++];
    if (marker == 0xd8 || marker == 0x01 || (marker >= 0xd0 && marker <= 0xd7)) continue;
    if (marker == 0xd9 || marker == 0xda) break;  // EOI / start of scan: no frame header
    if (i + 2 > n) break;
    const size_t length = (size_t{p[i]} << 8) | p[i + 1];
    if (length < 2) return absl::InvalidArgumentError("corrupt JPEG segment length");
    const bool is_sof =
        marker >= 0xc0 && marker <= 0xcf && marker != 0xc4 && marker != 0xc8 && marker != 0xcc;
    if (is_sof) {
      // length (2), precision (1), height (2), width (2).
      if (i + 7 > n) break;
      const uint32_t height = (uint32_t{p[i + 3]} << 8) | p[i + 4];
      const uint32_t width = (uint32_t{p[i + 5]} << 8) | p[i + 6];
      return wire::SizeFromProto(width, height, "JPEG header");
    }
    i += length;
  }
  return absl::InvalidArgumentError("JPEG has no frame header (truncated or corrupt)");
}

absl::Status CheckImage(const v1::Image& image, absl::string_view what, cv::Size expected) {
  const cv::Size declared(static_cast<int>(image.width()), static_cast<int>(image.height()));
  auto mismatch = [&](cv::Size actual) {
    return absl::InvalidArgumentError(
        absl::StrCat(what, " is ", SizeText(actual), ", calibration expects ", SizeText(expected)));
  };
  switch (image.encoding()) {
    case v1::IMAGE_ENCODING_GRAY8: {
      if (image.width() != static_cast<uint32_t>(expected.width) ||
          image.height() != static_cast<uint32_t>(expected.height)) {
        return mismatch(declared);
      }
      const size_t want = static_cast<size_t>(expected.area());
      if (image.data().size() != want) {
        return absl::InvalidArgumentError(absl::StrCat(what, " (GRAY8 ", SizeText(expected),
                                                       ") has ", image.data().size(),
                                                       " bytes, expected ", want));
      }
      return absl::OkStatus();
    }
    case v1::IMAGE_ENCODING_PNG:
    case v1::IMAGE_ENCODING_JPEG: {
      if ((image.width() != 0 || image.height() != 0) && declared != expected) {
        return mismatch(declared);
      }
      if (image.data().empty()) return absl::InvalidArgumentError(absl::StrCat(what, " is empty"));
      absl::StatusOr<cv::Size> size = PeekEncodedImageSize(image.data(), image.encoding());
      if (!size.ok()) {
        return absl::InvalidArgumentError(absl::StrCat(what, ": ", size.status().message()));
      }
      if (*size != expected) return mismatch(*size);
      return absl::OkStatus();
    }
    case v1::IMAGE_ENCODING_UNSPECIFIED:
      return absl::InvalidArgumentError(
          absl::StrCat(what, " has no encoding (expected GRAY8, PNG or JPEG)"));
    default:
      break;
  }
  return absl::InvalidArgumentError(
      absl::StrCat(what, " has unknown encoding ", static_cast<int>(image.encoding())));
}

absl::Status CheckDisparity(const v1::DisparityMap& disparity, cv::Size expected) {
  const cv::Size declared(static_cast<int>(disparity.width()),
                          static_cast<int>(disparity.height()));
  if (declared != expected) {
    return absl::InvalidArgumentError(absl::StrCat("disparity map is ", SizeText(declared),
                                                   ", calibration expects ", SizeText(expected)));
  }
  const size_t want = static_cast<size_t>(expected.area()) * sizeof(float);
  if (disparity.data().size() != want) {
    return absl::InvalidArgumentError(absl::StrCat("disparity map has ", disparity.data().size(),
                                                   " bytes, expected ", want,
                                                   " (float32 per pixel)"));
  }
  return absl::OkStatus();
}

absl::StatusOr<cv::Mat> DecodeImage(const v1::Image& image, const std::string& what,
                                    cv::Size expected) {
  if (image.encoding() == v1::IMAGE_ENCODING_GRAY8) {
    cv::Mat mat(expected, CV_8UC1);
    std::memcpy(mat.data, image.data().data(), image.data().size());
    return mat;
  }
  absl::StatusOr<cv::Mat> decoded = DecodeGrayImage(image.data(), what);
  if (!decoded.ok()) return decoded.status();
  if (decoded->size() != expected || decoded->type() != CV_8UC1) {
    return absl::InvalidArgumentError(absl::StrCat(what, " decodes to ", SizeText(decoded->size()),
                                                   ", calibration expects ", SizeText(expected)));
  }
  return decoded;
}

google::protobuf::Timestamp ToTimestamp(absl::Time t) {
  google::protobuf::Timestamp ts;
  const int64_t ns = absl::ToUnixNanos(t);
  int64_t seconds = ns / 1000000000;
  int64_t nanos = ns % 1000000000;
  if (nanos < 0) {
    nanos += 1000000000;
    seconds -= 1;
  }
  ts.set_seconds(seconds);
  ts.set_nanos(static_cast<int32_t>(nanos));
  return ts;
}

}  // namespace

// --- Frames ----------------------------------------------------------------

absl::StatusOr<cv::Size> PeekEncodedImageSize(const std::string& bytes,
                                              v1::ImageEncoding encoding) {
  switch (encoding) {
    case v1::IMAGE_ENCODING_PNG:
      return PeekPngSize(bytes);
    case v1::IMAGE_ENCODING_JPEG:
      return PeekJpegSize(bytes);
    default:
      break;
  }
  return absl::InvalidArgumentError("only PNG and JPEG carry a header to read");
}

absl::Status PrecheckFrame(const v1::Frame& frame, cv::Size image_size) {
  if (!frame.has_left() || !frame.has_right()) {
    return absl::InvalidArgumentError(absl::StrCat("frame ", frame.frame_index(), " lacks the ",
                                                   frame.has_left() ? "right" : "left", " image"));
  }
  if (absl::Status s = CheckImage(frame.left(), "left image", image_size); !s.ok()) return s;
  if (absl::Status s = CheckImage(frame.right(), "right image", image_size); !s.ok()) return s;
  if (frame.has_disparity()) {
    if (absl::Status s = CheckDisparity(frame.disparity(), image_size); !s.ok()) return s;
  }
  return absl::OkStatus();
}

absl::StatusOr<StereoFrame> DecodeFrame(const v1::Frame& frame, cv::Size image_size) {
  if (absl::Status s = PrecheckFrame(frame, image_size); !s.ok()) return s;
  StereoFrame out;
  out.timestamp_ns = frame.timestamp_ns();
  absl::StatusOr<cv::Mat> left = DecodeImage(frame.left(), "left image", image_size);
  if (!left.ok()) return left.status();
  absl::StatusOr<cv::Mat> right = DecodeImage(frame.right(), "right image", image_size);
  if (!right.ok()) return right.status();
  out.left = *std::move(left);
  out.right = *std::move(right);
  if (frame.has_disparity()) {
    static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__,
                  "disparity maps are little-endian float32 on the wire");
    out.disparity = cv::Mat(image_size, CV_32FC1);
    std::memcpy(out.disparity.data, frame.disparity().data().data(),
                frame.disparity().data().size());
  }
  return out;
}

// --- Answers ---------------------------------------------------------------

v1::PoseUpdate PoseUpdateFromEntry(const TrajectoryEntry& entry, bool replayed) {
  v1::PoseUpdate update;
  const TrackResult& r = entry.result;
  update.set_frame_index(entry.frame_index);
  update.set_timestamp_ns(r.timestamp_ns);
  update.set_state(wire::TrackingStateToProto(r.state));
  wire::Rigid3ToProto(r.prev_from_curr, update.mutable_prev_from_curr());
  wire::Rigid3ToProto(r.world_from_cam, update.mutable_world_from_cam());
  v1::TrackStats* stats = update.mutable_stats();
  stats->set_num_features(r.num_features);
  stats->set_num_stereo_matches(r.num_stereo_matches);
  stats->set_num_temporal_matches(r.num_temporal_matches);
  stats->set_num_inliers(r.num_inliers);
  stats->set_reprojection_rmse_px(r.reprojection_rmse_px);
  stats->set_is_keyframe(r.is_keyframe);
  stats->set_message(r.message);
  stats->set_disparity_offset_px(r.disparity_offset_px);
  stats->set_radial_k1(r.radial_k1);
  v1::StageTimings* t = update.mutable_timings();
  t->set_pyramid_ms(r.timings.pyramid_ms);
  t->set_detect_ms(r.timings.detect_ms);
  t->set_stereo_ms(r.timings.stereo_ms);
  t->set_temporal_ms(r.timings.temporal_ms);
  t->set_motion_ms(r.timings.motion_ms);
  t->set_total_ms(r.timings.total_ms);
  v1::ServerTimings* s = update.mutable_server_timings();
  s->set_queue_ms(entry.timings.queue_ms);
  s->set_decode_ms(entry.timings.decode_ms);
  s->set_total_ms(entry.timings.total_ms);
  update.set_replayed(replayed);
  return update;
}

v1::PoseUpdate ErrorPoseUpdate(uint64_t frame_index, int64_t timestamp_ns,
                               const absl::Status& error) {
  v1::PoseUpdate update;
  update.set_frame_index(frame_index);
  update.set_timestamp_ns(timestamp_ns);
  ToFrameError(error, update.mutable_error());
  return update;
}

void SessionInfoToProto(const SessionInfo& info, v1::SessionInfo* proto) {
  proto->set_session_id(info.id);
  proto->set_label(info.label);
  proto->set_frames_processed(info.frames_processed);
  proto->set_frames_replayed(info.frames_replayed);
  proto->set_frames_rejected(info.frames_rejected);
  if (info.last_frame_index.has_value()) proto->set_last_frame_index(*info.last_frame_index);
  proto->set_state(info.state.has_value() ? wire::TrackingStateToProto(*info.state)
                                          : v1::TRACKING_STATE_UNSPECIFIED);
  *proto->mutable_create_time() = ToTimestamp(info.create_time);
  *proto->mutable_last_activity_time() = ToTimestamp(info.last_activity_time);
  proto->set_num_track_streams(static_cast<uint32_t>(info.num_track_streams));
  proto->set_num_watchers(static_cast<uint32_t>(info.num_watchers));
  wire::RigToProto(info.rig, proto->mutable_rectified_calibration());
}

}  // namespace vo::server
