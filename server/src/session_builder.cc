#include "session_builder.h"

#include <cstdint>
#include <utility>

#include "absl/strings/str_cat.h"
#include "vo/core/stereo_odometry.h"
#include "vo/wire/core_conversion.h"

namespace vo::server {
namespace {

namespace v1 = ::vo::v1;

constexpr size_t kMaxLabelBytes = 256;

// A raw calibration's rectification maps are four float images of this
// size: refused before they are allocated.
absl::Status CheckPixels(cv::Size size, int64_t max_pixels) {
  const int64_t pixels = static_cast<int64_t>(size.width) * size.height;
  if (pixels <= max_pixels) return absl::OkStatus();
  return absl::InvalidArgumentError(
      absl::StrCat("images of ", size.width, "x", size.height, " have ", pixels,
                   " pixels, the server allows at most ", max_pixels, " (--max_image_pixels)"));
}

// Sets the rig, the size of the images on the wire and, for a raw
// calibration, the rectifier.
absl::Status ResolveCalibration(const v1::Calibration& calibration, int64_t max_pixels,
                                SessionConfig* config) {
  switch (calibration.model_case()) {
    case v1::Calibration::kRectified: {
      absl::StatusOr<StereoRig> rig = wire::RigFromProto(calibration.rectified());
      if (!rig.ok()) return rig.status();
      if (absl::Status s = CheckPixels(rig->image_size, max_pixels); !s.ok()) return s;
      config->rig = *rig;
      config->input_size = rig->image_size;
      return absl::OkStatus();
    }
    case v1::Calibration::kRaw: {
      absl::StatusOr<RawStereoCalibration> raw = wire::RawCalibrationFromProto(calibration.raw());
      if (!raw.ok()) return raw.status();
      if (absl::Status s = CheckPixels(raw->image_size, max_pixels); !s.ok()) return s;
      absl::StatusOr<StereoRectifier> rectifier = StereoRectifier::Create(*raw);
      if (!rectifier.ok()) {
        return absl::InvalidArgumentError(
            absl::StrCat("calibration.raw: ", rectifier.status().message()));
      }
      config->rig = rectifier->rig();
      config->input_size = raw->image_size;
      config->rectifier = *std::move(rectifier);
      return absl::OkStatus();
    }
    default:
      break;
  }
  return absl::InvalidArgumentError("calibration is not set (rectified or raw)");
}

// The client's options over the server's defaults; the thread count stays
// the server's (--engine_threads).
absl::StatusOr<StereoOdometryOptions> ResolveOptions(const v1::OdometryOptions& proto,
                                                     const StereoOdometryOptions& defaults) {
  StereoOdometryOptions options = defaults;
  if (absl::Status s = wire::ApplyOptionsProto(proto, &options); !s.ok()) return s;
  options.num_threads = defaults.num_threads;
  if (absl::Status s = options.Validate(); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("options: ", s.message()));
  }
  return options;
}

}  // namespace

absl::StatusOr<std::shared_ptr<Session>> BuildSession(const v1::CreateSessionRequest& request,
                                                      const std::string& principal,
                                                      const std::string& id,
                                                      const VoServiceOptions& options,
                                                      WorkerPool* pool, Metrics* metrics) {
  SessionConfig config;
  config.principal = principal;
  if (request.label().size() > kMaxLabelBytes) {
    return absl::InvalidArgumentError(absl::StrCat("label has ", request.label().size(),
                                                   " bytes, at most ", kMaxLabelBytes, " allowed"));
  }
  config.label = request.label();
  if (absl::Status s =
          ResolveCalibration(request.calibration(), options.limits.max_image_pixels, &config);
      !s.ok()) {
    return s;
  }
  absl::StatusOr<StereoOdometryOptions> engine_options =
      ResolveOptions(request.options(), options.engine_defaults);
  if (!engine_options.ok()) return engine_options.status();
  config.options = *engine_options;

  Rigid3d world_from_cam0;
  if (request.has_world_from_cam0()) {
    absl::StatusOr<Rigid3d> pose =
        wire::Rigid3FromProto(request.world_from_cam0(), "world_from_cam0");
    if (!pose.ok()) return pose.status();
    world_from_cam0 = *pose;
  }
  absl::StatusOr<std::unique_ptr<StereoOdometry>> engine =
      StereoOdometry::Create(config.rig, config.options, world_from_cam0);
  if (!engine.ok()) return engine.status();
  return std::make_shared<Session>(id, std::move(config), *std::move(engine), pool, metrics,
                                   options.clock);
}

}  // namespace vo::server
