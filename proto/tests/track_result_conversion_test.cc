// The TrackResult <-> PoseUpdate mapping (vo/wire/track_result_conversion.h)
// from a result whose every field differs from its default: a field the
// mapping forgets comes back as the default and fails here.

#include "vo/wire/track_result_conversion.h"

#include <google/protobuf/descriptor.h>
#include <google/protobuf/message.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <limits>
#include <string>
#include <vector>

namespace vo::wire {
namespace {

namespace v1 = ::vo::v1;

TrackResult FullySetResult() {
  TrackResult r;
  r.timestamp_ns = 1234567890123;
  r.state = TrackingState::kTracking;
  // Not unit length to the last bit: the mapping must not normalise.
  r.prev_from_curr.rotation = Eigen::Quaterniond(0.9999999999, 0.001, -0.002, 0.0003);
  r.prev_from_curr.translation = Eigen::Vector3d(0.01, -0.02, 0.9 + 1e-12);
  r.world_from_cam.rotation = Eigen::Quaterniond(0.5, 0.5, -0.5, 0.5000000001);
  r.world_from_cam.translation = Eigen::Vector3d(12.5, -3.25, 401.0625);
  r.num_features = 1500;
  r.num_stereo_matches = 1200;
  r.num_temporal_matches = 1000;
  r.num_inliers = 900;
  r.reprojection_rmse_px = 0.3125;
  r.disparity_offset_px = -0.125;
  r.radial_k1 = -0.0061;
  r.is_keyframe = true;
  r.message = "tracked from the zero-motion prediction";
  r.timings.pyramid_ms = 1.5;
  r.timings.detect_ms = 2.25;
  r.timings.stereo_ms = 3.125;
  r.timings.temporal_ms = 4.0625;
  r.timings.motion_ms = 5.5;
  r.timings.total_ms = 17.75;
  r.timings.dense_ms = 6.375;
  return r;
}

void ExpectSameRigid(const Rigid3d& a, const Rigid3d& b) {
  EXPECT_EQ(a.rotation.coeffs(), b.rotation.coeffs());
  EXPECT_EQ(a.translation, b.translation);
}

// Every field of `message` (and of its sub-messages) is set: a proto field
// that the mapping never writes shows up here.
void ExpectEveryFieldSet(const google::protobuf::Message& message,
                         const std::vector<std::string>& not_the_engines) {
  const google::protobuf::Descriptor* d = message.GetDescriptor();
  const google::protobuf::Reflection* reflection = message.GetReflection();
  for (int i = 0; i < d->field_count(); ++i) {
    const google::protobuf::FieldDescriptor* field = d->field(i);
    if (std::find(not_the_engines.begin(), not_the_engines.end(), field->name()) !=
        not_the_engines.end()) {
      continue;
    }
    ASSERT_TRUE(reflection->HasField(message, field)) << field->full_name() << " is not set";
    if (field->type() == google::protobuf::FieldDescriptor::TYPE_MESSAGE) {
      ExpectEveryFieldSet(reflection->GetMessage(message, field), {});
    }
  }
}

TEST(TrackResultProto, FullySetResultRoundTripsBitForBit) {
  const TrackResult in = FullySetResult();
  v1::PoseUpdate update;
  TrackResultToProto(in, &update);
  ExpectEveryFieldSet(update, {"frame_index", "error", "server_timings", "replayed"});

  absl::StatusOr<TrackResult> out = TrackResultFromProto(update);
  ASSERT_TRUE(out.ok()) << out.status();
  EXPECT_EQ(out->timestamp_ns, in.timestamp_ns);
  EXPECT_EQ(out->state, in.state);
  ExpectSameRigid(out->prev_from_curr, in.prev_from_curr);
  ExpectSameRigid(out->world_from_cam, in.world_from_cam);
  EXPECT_EQ(out->num_features, in.num_features);
  EXPECT_EQ(out->num_stereo_matches, in.num_stereo_matches);
  EXPECT_EQ(out->num_temporal_matches, in.num_temporal_matches);
  EXPECT_EQ(out->num_inliers, in.num_inliers);
  EXPECT_EQ(out->reprojection_rmse_px, in.reprojection_rmse_px);
  EXPECT_EQ(out->disparity_offset_px, in.disparity_offset_px);
  EXPECT_EQ(out->radial_k1, in.radial_k1);
  EXPECT_EQ(out->is_keyframe, in.is_keyframe);
  EXPECT_EQ(out->message, in.message);
  EXPECT_EQ(out->timings.pyramid_ms, in.timings.pyramid_ms);
  EXPECT_EQ(out->timings.detect_ms, in.timings.detect_ms);
  EXPECT_EQ(out->timings.stereo_ms, in.timings.stereo_ms);
  EXPECT_EQ(out->timings.temporal_ms, in.timings.temporal_ms);
  EXPECT_EQ(out->timings.motion_ms, in.timings.motion_ms);
  EXPECT_EQ(out->timings.total_ms, in.timings.total_ms);
  EXPECT_EQ(out->timings.dense_ms, in.timings.dense_ms);

  // And back again: nothing is lost on the second trip either.
  v1::PoseUpdate again;
  TrackResultToProto(*out, &again);
  EXPECT_EQ(again.SerializeAsString(), update.SerializeAsString());
}

TEST(TrackResultProto, AnswerWithAnErrorGivesThatError) {
  v1::PoseUpdate update;
  update.mutable_error()->set_code(static_cast<int>(absl::StatusCode::kFailedPrecondition));
  update.mutable_error()->set_message("timestamps must increase");
  absl::StatusOr<TrackResult> out = TrackResultFromProto(update);
  EXPECT_EQ(out.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(out.status().message(), "timestamps must increase");

  update.mutable_error()->set_code(99);
  EXPECT_EQ(FrameErrorFromProto(update).code(), absl::StatusCode::kUnknown);
  EXPECT_TRUE(FrameErrorFromProto(v1::PoseUpdate()).ok());
}

TEST(TrackResultProto, NonFinitePoseIsRefusedNamingTheField) {
  v1::PoseUpdate update;
  TrackResultToProto(FullySetResult(), &update);
  update.mutable_world_from_cam()->mutable_translation()->set_x(
      std::numeric_limits<double>::quiet_NaN());
  absl::StatusOr<TrackResult> out = TrackResultFromProto(update);
  EXPECT_EQ(out.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(out.status().message().find("world_from_cam"), absl::string_view::npos) << out.status();
}

}  // namespace
}  // namespace vo::wire
