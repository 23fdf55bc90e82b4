#include "proto_conversion.h"

#include <cmath>
#include <cstring>
#include <memory>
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

IncomingFrame IncomingFrameFromProto(v1::Frame frame) {
  IncomingFrame incoming;
  incoming.index = frame.frame_index();
  incoming.timestamp_ns = frame.timestamp_ns();
  // Shared, not copied: std::function needs a copyable target, and a frame
  // can be megabytes.
  auto message = std::make_shared<const v1::Frame>(std::move(frame));
  incoming.decode = [message](cv::Size input_size) { return DecodeFrame(*message, input_size); };
  return incoming;
}

// --- Answers ---------------------------------------------------------------

v1::PoseUpdate PoseUpdateFromAnswer(const FrameAnswer& answer) {
  if (!answer.status.ok()) {
    return ErrorPoseUpdate(answer.frame_index, answer.timestamp_ns, answer.status);
  }
  return PoseUpdateFromEntry(answer.entry, answer.replayed);
}

v1::PoseUpdate PoseUpdateFromEntry(const TrajectoryEntry& entry, bool replayed) {
  v1::PoseUpdate update;
  update.set_frame_index(entry.frame_index);
  wire::TrackResultToProto(entry.result, &update);
  v1::ServerTimings* s = update.mutable_server_timings();
  s->set_queue_ms(entry.timings.queue_ms);
  s->set_decode_ms(entry.timings.decode_ms);
  s->set_total_ms(entry.timings.total_ms);
  update.set_replayed(replayed);
  return update;
}

absl::StatusOr<TrajectoryEntry> EntryFromPoseUpdate(const v1::PoseUpdate& update) {
  if (update.has_error()) return absl::InvalidArgumentError("an error answer holds no pose");
  absl::StatusOr<TrackResult> result = wire::TrackResultFromProto(update);
  if (!result.ok()) return result.status();
  TrajectoryEntry entry;
  entry.frame_index = update.frame_index();
  entry.result = *std::move(result);
  entry.timings.queue_ms = update.server_timings().queue_ms();
  entry.timings.decode_ms = update.server_timings().decode_ms();
  entry.timings.total_ms = update.server_timings().total_ms();
  return entry;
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
