#include "vo/wire/track_result_conversion.h"

#include <utility>

#include "vo/wire/core_conversion.h"

namespace vo::wire {
namespace {

namespace v1 = ::vo::v1;

void StatsToProto(const TrackResult& r, v1::TrackStats* stats) {
  stats->set_num_features(r.num_features);
  stats->set_num_stereo_matches(r.num_stereo_matches);
  stats->set_num_temporal_matches(r.num_temporal_matches);
  stats->set_num_inliers(r.num_inliers);
  stats->set_reprojection_rmse_px(r.reprojection_rmse_px);
  stats->set_is_keyframe(r.is_keyframe);
  stats->set_message(r.message);
  stats->set_disparity_offset_px(r.disparity_offset_px);
  stats->set_radial_k1(r.radial_k1);
}

void StatsFromProto(const v1::TrackStats& stats, TrackResult* r) {
  r->num_features = stats.num_features();
  r->num_stereo_matches = stats.num_stereo_matches();
  r->num_temporal_matches = stats.num_temporal_matches();
  r->num_inliers = stats.num_inliers();
  r->reprojection_rmse_px = stats.reprojection_rmse_px();
  r->is_keyframe = stats.is_keyframe();
  r->message = stats.message();
  r->disparity_offset_px = stats.disparity_offset_px();
  r->radial_k1 = stats.radial_k1();
}

void TimingsToProto(const StageTimings& t, v1::StageTimings* proto) {
  proto->set_pyramid_ms(t.pyramid_ms);
  proto->set_detect_ms(t.detect_ms);
  proto->set_stereo_ms(t.stereo_ms);
  proto->set_temporal_ms(t.temporal_ms);
  proto->set_motion_ms(t.motion_ms);
  proto->set_total_ms(t.total_ms);
  proto->set_dense_ms(t.dense_ms);
}

StageTimings TimingsFromProto(const v1::StageTimings& proto) {
  StageTimings t;
  t.pyramid_ms = proto.pyramid_ms();
  t.detect_ms = proto.detect_ms();
  t.stereo_ms = proto.stereo_ms();
  t.temporal_ms = proto.temporal_ms();
  t.motion_ms = proto.motion_ms();
  t.total_ms = proto.total_ms();
  t.dense_ms = proto.dense_ms();
  return t;
}

}  // namespace

void TrackResultToProto(const TrackResult& result, v1::PoseUpdate* update) {
  update->set_timestamp_ns(result.timestamp_ns);
  update->set_state(TrackingStateToProto(result.state));
  Rigid3ToProto(result.prev_from_curr, update->mutable_prev_from_curr());
  Rigid3ToProto(result.world_from_cam, update->mutable_world_from_cam());
  StatsToProto(result, update->mutable_stats());
  TimingsToProto(result.timings, update->mutable_timings());
}

absl::StatusOr<TrackResult> TrackResultFromProto(const v1::PoseUpdate& update) {
  if (update.has_error()) return FrameErrorFromProto(update);
  absl::StatusOr<Rigid3d> prev_from_curr =
      Rigid3FromProto(update.prev_from_curr(), "prev_from_curr", Quaternion::kAsSent);
  if (!prev_from_curr.ok()) return prev_from_curr.status();
  absl::StatusOr<Rigid3d> world_from_cam =
      Rigid3FromProto(update.world_from_cam(), "world_from_cam", Quaternion::kAsSent);
  if (!world_from_cam.ok()) return world_from_cam.status();
  TrackResult r;
  r.timestamp_ns = update.timestamp_ns();
  r.state = TrackingStateFromProto(update.state());
  r.prev_from_curr = *prev_from_curr;
  r.world_from_cam = *world_from_cam;
  StatsFromProto(update.stats(), &r);
  r.timings = TimingsFromProto(update.timings());
  return r;
}

absl::Status FrameErrorFromProto(const v1::PoseUpdate& update) {
  if (!update.has_error()) return absl::OkStatus();
  int code = update.error().code();
  if (code <= 0 || code > 16) code = static_cast<int>(absl::StatusCode::kUnknown);
  return absl::Status(static_cast<absl::StatusCode>(code), update.error().message());
}

}  // namespace vo::wire
