#ifndef VO_WIRE_TRACK_RESULT_CONVERSION_H_
#define VO_WIRE_TRACK_RESULT_CONVERSION_H_

// The one mapping between a core TrackResult and the vo.v1.PoseUpdate that
// carries it: the server writes answers with it, the client reads them with
// it, so a field added on one side cannot be forgotten on the other.

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "vo/core/stereo_odometry.h"
#include "vo/v1/visual_odometry.pb.h"

namespace vo::wire {

// Sets every field of `update` that a TrackResult has (timestamp, state,
// poses, stats, engine timings). The frame index, error, server timings and
// the replayed flag are not the engine's: the caller sets those.
void TrackResultToProto(const TrackResult& result, vo::v1::PoseUpdate* update);

// The TrackResult of an answer. Poses are taken bit for bit
// (Quaternion::kAsSent), so a streamed trajectory equals an in-process one.
// An answer with an error gives that error (FrameErrorFromProto); a pose
// that is not finite is InvalidArgument naming the field.
absl::StatusOr<TrackResult> TrackResultFromProto(const vo::v1::PoseUpdate& update);

// The per-frame error of an answer as a status (OK when it has none). Codes
// outside google.rpc.Code read as UNKNOWN.
absl::Status FrameErrorFromProto(const vo::v1::PoseUpdate& update);

}  // namespace vo::wire

#endif  // VO_WIRE_TRACK_RESULT_CONVERSION_H_
