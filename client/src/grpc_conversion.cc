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

}  // namespace vo::client
