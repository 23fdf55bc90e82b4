#include "vo_service.h"

#include <gmock/gmock.h>
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <string>
#include <thread>
#include <vector>

#include "service_harness.h"
#include "vo/core/stereo_odometry.h"
#include "vo/core/trajectory_io.h"

namespace vo::server {
namespace {

namespace v1 = ::vo::v1;
using testing::CreateSampleSession;
using ::testing::HasSubstr;
using testing::PollUntil;
using testing::Sample;
using testing::SampleFrame;
using testing::SampleSessionRequest;
using testing::ServiceHarness;
using testing::SessionInfoOf;
using testing::SyncTrack;

// world_from_cam of the first `n` sample frames from an in-process engine
// with the server's defaults (one engine thread).
std::vector<Rigid3d> ReferencePoses(int n) {
  StereoOdometryOptions options;
  options.num_threads = 1;
  auto engine = StereoOdometry::Create(Sample().rig(), options);
  EXPECT_TRUE(engine.ok()) << engine.status();
  std::vector<Rigid3d> poses;
  for (int i = 0; i < n; ++i) {
    absl::StatusOr<StereoFrame> frame = Sample().LoadFrame(i);
    EXPECT_TRUE(frame.ok()) << frame.status();
    absl::StatusOr<TrackResult> result = (*engine)->Track(*frame);
    EXPECT_TRUE(result.ok()) << result.status();
    poses.push_back(result->world_from_cam);
  }
  return poses;
}

void ExpectSamePose(const v1::Rigid3& actual, const Rigid3d& expected) {
  EXPECT_EQ(actual.rotation().w(), expected.rotation.w());
  EXPECT_EQ(actual.rotation().x(), expected.rotation.x());
  EXPECT_EQ(actual.rotation().y(), expected.rotation.y());
  EXPECT_EQ(actual.rotation().z(), expected.rotation.z());
  EXPECT_EQ(actual.translation().x(), expected.translation.x());
  EXPECT_EQ(actual.translation().y(), expected.translation.y());
  EXPECT_EQ(actual.translation().z(), expected.translation.z());
}

TEST(VoService, CreateSessionReturnsRandomIdAndResolvedOptions) {
  ServiceHarness harness;
  v1::CreateSessionRequest request = SampleSessionRequest();
  request.mutable_options()->mutable_features()->set_fast_threshold(20);
  request.mutable_options()->set_depth(v1::DEPTH_SOURCE_STEREO_SGBM);
  request.set_label("robot-7");
  grpc::ClientContext context;
  v1::CreateSessionResponse response;
  ASSERT_TRUE(harness.stub().CreateSession(&context, request, &response).ok());
  EXPECT_THAT(response.session_id(), ::testing::MatchesRegex("[0-9a-f]{32}"));
  // Set fields win, unset ones are the engine defaults.
  EXPECT_EQ(response.resolved_options().features().fast_threshold(), 20);
  EXPECT_EQ(response.resolved_options().depth(), v1::DEPTH_SOURCE_STEREO_SGBM);
  EXPECT_EQ(response.resolved_options().features().bucket_width_px(),
            FeatureOptions().bucket_width_px);
  EXPECT_TRUE(response.resolved_options().ransac().has_seed());
  EXPECT_EQ(response.resolved_options().ransac().seed(), RansacOptions().seed);
  EXPECT_EQ(response.rectified_calibration().width(), 1241u);
  EXPECT_EQ(response.rectified_calibration().height(), 376u);
  EXPECT_EQ(response.limits().max_frames_in_flight(), 4u);
  // Also in the response's initial metadata, where a proxy learns the route
  // (HAProxy: stick store-response res.hdr(x-vo-session)).
  const auto& initial = context.GetServerInitialMetadata();
  const auto header = initial.find(kSessionMetadataKey);
  ASSERT_NE(header, initial.end());
  EXPECT_EQ(std::string(header->second.data(), header->second.size()), response.session_id());

  const std::string second = CreateSampleSession(harness.stub());
  EXPECT_NE(second, response.session_id());
  EXPECT_EQ(SessionInfoOf(harness.stub(), response.session_id()).label(), "robot-7");
}

TEST(VoService, InvalidCreateSessionRequestsAreInvalidArgument) {
  testing::HarnessOptions options;
  options.max_image_pixels = 1000 * 300;
  ServiceHarness harness(options);
  auto create = [&](const v1::CreateSessionRequest& request) {
    grpc::ClientContext context;
    v1::CreateSessionResponse response;
    return harness.stub().CreateSession(&context, request, &response);
  };
  const grpc::Status no_calibration = create(v1::CreateSessionRequest());
  EXPECT_EQ(no_calibration.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(no_calibration.error_message(), HasSubstr("calibration is not set"));

  v1::CreateSessionRequest long_label = SampleSessionRequest();
  long_label.set_label(std::string(257, 'x'));
  const grpc::Status label = create(long_label);
  EXPECT_EQ(label.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(label.error_message(), HasSubstr("label has 257 bytes, at most 256 allowed"));

  v1::CreateSessionRequest bad_fx = SampleSessionRequest();
  bad_fx.mutable_calibration()->mutable_rectified()->set_fx(0.0);
  EXPECT_EQ(create(bad_fx).error_code(), grpc::StatusCode::INVALID_ARGUMENT);

  // 1241 x 376 = 466616 pixels, above this server's 300000.
  const grpc::Status too_big = create(SampleSessionRequest());
  EXPECT_EQ(too_big.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(too_big.error_message(), HasSubstr("466616 pixels"));

  v1::CreateSessionRequest bad_options = SampleSessionRequest();
  bad_options.mutable_calibration()->mutable_rectified()->set_width(900);
  bad_options.mutable_options()->mutable_ransac()->set_confidence(2.0);
  EXPECT_EQ(create(bad_options).error_code(), grpc::StatusCode::INVALID_ARGUMENT);

  v1::CreateSessionRequest bad_raw = SampleSessionRequest();
  bad_raw.mutable_calibration()->mutable_raw()->add_k1(1.0);  // 1 value instead of 9
  const grpc::Status raw = create(bad_raw);
  EXPECT_EQ(raw.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(raw.error_message(), HasSubstr("calibration.raw.k1 has 1 values"));

  // A raw calibration of 30000 x 30000 is refused before its rectification
  // maps (4 float images, 14 GB) are built.
  v1::CreateSessionRequest huge_raw = SampleSessionRequest();
  v1::RawCalibration* r = huge_raw.mutable_calibration()->mutable_raw();
  for (int i = 0; i < 9; ++i) r->add_k1(i == 0 || i == 4 ? 700.0 : i == 8 ? 1.0 : 0.0);
  r->set_k1(2, 15000.0);
  r->set_k1(5, 15000.0);
  *r->mutable_k2() = r->k1();
  for (int i = 0; i < 9; ++i) r->add_r(i % 4 == 0 ? 1.0 : 0.0);
  r->add_t(-0.5);
  r->add_t(0.0);
  r->add_t(0.0);
  r->set_width(30000);
  r->set_height(30000);
  const grpc::Status huge = create(huge_raw);
  EXPECT_EQ(huge.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(huge.error_message(), HasSubstr("900000000 pixels"));
  EXPECT_EQ(harness.registry().size(), 0u);
}

TEST(VoService, UnknownSessionIsNotFound) {
  ServiceHarness harness;
  const std::string unknown(32, 'a');
  SyncTrack track(harness.stub());
  ASSERT_TRUE(track.Write(SampleFrame(unknown, 0)));
  const grpc::Status status = track.Finish();
  EXPECT_EQ(status.error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_THAT(status.error_message(), HasSubstr("unknown session id"));
  EXPECT_EQ(track.extra_answers(), 0);

  {
    grpc::ClientContext context;
    v1::GetTrajectoryRequest request;
    request.set_session_id(unknown);
    v1::GetTrajectoryResponse response;
    EXPECT_EQ(harness.stub().GetTrajectory(&context, request, &response).error_code(),
              grpc::StatusCode::NOT_FOUND);
  }
  {
    grpc::ClientContext context;
    v1::CloseSessionRequest request;
    request.set_session_id(unknown);
    v1::CloseSessionResponse response;
    EXPECT_EQ(harness.stub().CloseSession(&context, request, &response).error_code(),
              grpc::StatusCode::NOT_FOUND);
  }
  {
    grpc::ClientContext context;
    v1::WatchSessionRequest request;
    request.set_session_id(unknown);
    auto reader = harness.stub().WatchSession(&context, request);
    v1::PoseUpdate update;
    EXPECT_FALSE(reader->Read(&update));
    EXPECT_EQ(reader->Finish().error_code(), grpc::StatusCode::NOT_FOUND);
  }
}

TEST(VoService, OversizedMessageEndsTheStreamAndTheSessionResumes) {
  testing::HarnessOptions options;
  options.max_message_bytes = 8 << 20;
  ServiceHarness harness(options);
  const std::string id = CreateSampleSession(harness.stub());
  {
    SyncTrack track(harness.stub());
    EXPECT_FALSE(track.Send(SampleFrame(id, 0)).has_error());
    v1::Frame huge = SampleFrame(id, 1);
    huge.mutable_left()->set_encoding(v1::IMAGE_ENCODING_GRAY8);
    huge.mutable_left()->mutable_data()->assign(100 << 20, '\x7f');  // 100 MB
    track.Write(huge);
    const grpc::Status status = track.Finish();
    EXPECT_EQ(status.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << status.error_message();
    EXPECT_EQ(track.extra_answers(), 0);
  }
  // The session survived; a new stream continues it, and an empty frame on
  // it is a per-frame error that does not end the stream.
  SyncTrack track(harness.stub());
  v1::Frame empty;
  empty.set_session_id(id);
  empty.set_frame_index(1);
  empty.set_timestamp_ns(SampleFrame(id, 1).timestamp_ns());
  const v1::PoseUpdate refused = track.Send(empty);
  ASSERT_TRUE(refused.has_error());
  EXPECT_EQ(refused.error().code(), static_cast<int>(grpc::StatusCode::INVALID_ARGUMENT));
  EXPECT_THAT(refused.error().message(), HasSubstr("frame 1 lacks the left image"));
  const v1::PoseUpdate next = track.Send(SampleFrame(id, 2));
  EXPECT_FALSE(next.has_error()) << next.error().message();
  EXPECT_EQ(next.frame_index(), 2u);
  EXPECT_EQ(next.state(), v1::TRACKING_STATE_TRACKING);
  EXPECT_TRUE(track.Finish().ok());
  const v1::SessionInfo info = SessionInfoOf(harness.stub(), id);
  EXPECT_EQ(info.frames_processed(), 2u);
  EXPECT_EQ(info.frames_rejected(), 1u);
}

TEST(VoService, FirstFrameWithoutSessionIdIsInvalidArgument) {
  ServiceHarness harness;
  SyncTrack track(harness.stub());
  ASSERT_TRUE(track.Write(SampleFrame("", 0)));
  EXPECT_EQ(track.Finish().error_code(), grpc::StatusCode::INVALID_ARGUMENT);
}

TEST(VoService, MaxSessionsIsResourceExhausted) {
  testing::HarnessOptions options;
  options.max_sessions = 2;
  ServiceHarness harness(options);
  const std::string first = CreateSampleSession(harness.stub());
  CreateSampleSession(harness.stub());
  {
    grpc::ClientContext context;
    v1::CreateSessionResponse response;
    const grpc::Status status =
        harness.stub().CreateSession(&context, SampleSessionRequest(), &response);
    EXPECT_EQ(status.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
    EXPECT_THAT(status.error_message(), HasSubstr("the limit (--max_sessions) is 2"));
  }
  // Closing one frees its slot.
  grpc::ClientContext context;
  v1::CloseSessionRequest close;
  close.set_session_id(first);
  v1::CloseSessionResponse closed;
  ASSERT_TRUE(harness.stub().CloseSession(&context, close, &closed).ok());
  EXPECT_EQ(closed.session().session_id(), first);
  CreateSampleSession(harness.stub());
  EXPECT_EQ(harness.registry().size(), 2u);
}

TEST(VoService, BadFramesGetPerFrameErrorsAndTheSessionGoesOn) {
  ServiceHarness harness;
  const std::string id = CreateSampleSession(harness.stub());
  const std::vector<Rigid3d> reference = ReferencePoses(3);
  SyncTrack track(harness.stub());

  v1::PoseUpdate ok0 = track.Send(SampleFrame(id, 0));
  EXPECT_FALSE(ok0.has_error());
  EXPECT_EQ(ok0.state(), v1::TRACKING_STATE_INITIALIZING);

  v1::Frame corrupt = SampleFrame(id, 1);
  corrupt.mutable_left()->mutable_data()->resize(100);  // truncated PNG
  v1::PoseUpdate e1 = track.Send(corrupt);
  ASSERT_TRUE(e1.has_error());
  EXPECT_EQ(e1.frame_index(), 1u);
  EXPECT_EQ(e1.error().code(), static_cast<int>(grpc::StatusCode::INVALID_ARGUMENT));

  v1::Frame small = SampleFrame(id, 2);
  small.mutable_left()->set_encoding(v1::IMAGE_ENCODING_GRAY8);
  small.mutable_left()->set_width(100);
  small.mutable_left()->set_height(50);
  small.mutable_left()->set_data(std::string(5000, '\x80'));
  v1::PoseUpdate e2 = track.Send(small);
  ASSERT_TRUE(e2.has_error());
  EXPECT_EQ(e2.error().code(), static_cast<int>(grpc::StatusCode::INVALID_ARGUMENT));
  EXPECT_EQ(e2.error().message(), "left image is 100x50, calibration expects 1241x376");

  v1::Frame gray_short = SampleFrame(id, 3);
  gray_short.mutable_right()->set_encoding(v1::IMAGE_ENCODING_GRAY8);
  gray_short.mutable_right()->set_width(1241);
  gray_short.mutable_right()->set_height(376);
  gray_short.mutable_right()->set_data(std::string(1000, '\0'));
  v1::PoseUpdate e3 = track.Send(gray_short);
  ASSERT_TRUE(e3.has_error());
  EXPECT_THAT(e3.error().message(), HasSubstr("has 1000 bytes, expected 466616"));

  // Frame 1 of the sequence, under a later index (gaps are allowed).
  v1::Frame frame1 = SampleFrame(id, 1);
  frame1.set_frame_index(4);
  v1::PoseUpdate ok4 = track.Send(frame1);
  ASSERT_FALSE(ok4.has_error()) << ok4.error().message();
  EXPECT_EQ(ok4.state(), v1::TRACKING_STATE_TRACKING);
  ExpectSamePose(ok4.world_from_cam(), reference[1]);

  // The same index again in this stream.
  v1::PoseUpdate e4 = track.Send(frame1);
  ASSERT_TRUE(e4.has_error());
  EXPECT_EQ(e4.error().code(), static_cast<int>(grpc::StatusCode::INVALID_ARGUMENT));
  EXPECT_THAT(e4.error().message(), HasSubstr("frame index 4 does not increase"));

  // A timestamp that does not increase: the engine refuses it.
  v1::Frame stale = SampleFrame(id, 2);
  stale.set_frame_index(5);
  stale.set_timestamp_ns(0);
  v1::PoseUpdate e5 = track.Send(stale);
  ASSERT_TRUE(e5.has_error());
  EXPECT_EQ(e5.error().code(), static_cast<int>(grpc::StatusCode::FAILED_PRECONDITION));

  v1::Frame frame2 = SampleFrame(id, 2);
  frame2.set_frame_index(6);
  v1::PoseUpdate ok6 = track.Send(frame2);
  ASSERT_FALSE(ok6.has_error()) << ok6.error().message();
  ExpectSamePose(ok6.world_from_cam(), reference[2]);

  EXPECT_TRUE(track.Finish().ok());
  const v1::SessionInfo info = SessionInfoOf(harness.stub(), id);
  EXPECT_EQ(info.frames_processed(), 3u);
  EXPECT_EQ(info.frames_rejected(), 5u);
  EXPECT_EQ(info.frames_replayed(), 0u);
  EXPECT_EQ(info.last_frame_index(), 6u);
  EXPECT_EQ(harness.metrics().frame_errors(absl::StatusCode::kInvalidArgument), 4u);
  EXPECT_EQ(harness.metrics().frame_errors(absl::StatusCode::kFailedPrecondition), 1u);
}

TEST(VoService, ResumedStreamIsAnsweredFromTheTrajectory) {
  ServiceHarness harness;
  const std::string id = CreateSampleSession(harness.stub());
  const std::vector<Rigid3d> reference = ReferencePoses(8);
  std::vector<v1::PoseUpdate> first_answers;
  {
    SyncTrack track(harness.stub());
    for (int i = 0; i < 5; ++i) first_answers.push_back(track.Send(SampleFrame(id, i)));
    EXPECT_TRUE(track.Finish().ok());
  }
  {
    // Resume from frame 3: 3 and 4 are replays, 5..7 are new.
    SyncTrack track(harness.stub());
    for (int i = 3; i < 8; ++i) {
      const v1::PoseUpdate update = track.Send(SampleFrame(id, i));
      ASSERT_FALSE(update.has_error()) << update.error().message();
      EXPECT_EQ(update.frame_index(), static_cast<uint64_t>(i));
      EXPECT_EQ(update.replayed(), i <= 4) << "frame " << i;
      ExpectSamePose(update.world_from_cam(), reference[i]);
      if (i <= 4) {
        // The original answer, word for word, apart from the flag.
        v1::PoseUpdate unflagged = update;
        unflagged.set_replayed(false);
        EXPECT_EQ(unflagged.SerializeAsString(), first_answers[i].SerializeAsString());
      }
    }
    EXPECT_TRUE(track.Finish().ok());
  }
  v1::SessionInfo info = SessionInfoOf(harness.stub(), id);
  EXPECT_EQ(info.frames_processed(), 8u);
  EXPECT_EQ(info.frames_replayed(), 2u);
  EXPECT_EQ(info.frames_rejected(), 0u);
  {
    // An index that was skipped cannot be replayed; the session goes on.
    SyncTrack track(harness.stub());
    v1::Frame frame8 = SampleFrame(id, 8);
    frame8.set_frame_index(10);
    ASSERT_FALSE(track.Send(frame8).has_error());
    v1::Frame late = SampleFrame(id, 9);
    late.set_frame_index(9);  // never sent, now below the last processed (10)
    // Same stream: 9 < 10 does not increase.
    EXPECT_TRUE(track.Send(late).has_error());
    EXPECT_TRUE(track.Finish().ok());
    SyncTrack resumed(harness.stub());
    const v1::PoseUpdate skipped = resumed.Send(late);
    ASSERT_TRUE(skipped.has_error());
    EXPECT_EQ(skipped.error().code(), static_cast<int>(grpc::StatusCode::FAILED_PRECONDITION));
    EXPECT_THAT(skipped.error().message(), HasSubstr("was not processed by this session"));
    EXPECT_TRUE(resumed.Finish().ok());
  }
  info = SessionInfoOf(harness.stub(), id);
  EXPECT_EQ(info.frames_processed(), 9u);
  EXPECT_EQ(info.frames_replayed(), 2u);
  EXPECT_EQ(info.frames_rejected(), 2u);
  EXPECT_EQ(harness.metrics().frames_processed(), 9u);
  EXPECT_EQ(harness.metrics().frames_replayed(), 2u);
}

TEST(VoService, FramesInFlightAreAnsweredInOrder) {
  ServiceHarness harness;
  const std::string id = CreateSampleSession(harness.stub());
  SyncTrack track(harness.stub());
  // A full window written before any answer is read: the server reads all
  // of it (decoding in parallel) and answers in order. (More than the window
  // would deadlock here: the in-process transport completes a write only
  // when the peer reads, and the server stops reading at the window.)
  for (int i = 0; i < 4; ++i) ASSERT_TRUE(track.Write(SampleFrame(id, i)));
  for (int i = 0; i < 4; ++i) {
    v1::PoseUpdate update;
    ASSERT_TRUE(track.Read(&update));
    EXPECT_EQ(update.frame_index(), static_cast<uint64_t>(i));
    EXPECT_FALSE(update.has_error());
  }
  EXPECT_TRUE(track.Finish().ok());
  EXPECT_EQ(track.extra_answers(), 0);
}

TEST(VoService, WatcherStartedMidSequenceGetsEveryLaterPoseInOrder) {
  ServiceHarness harness;
  const std::string id = CreateSampleSession(harness.stub());
  SyncTrack track(harness.stub());
  for (int i = 0; i < 3; ++i) ASSERT_FALSE(track.Send(SampleFrame(id, i)).has_error());

  std::vector<v1::PoseUpdate> live, with_history;
  grpc::Status live_status, history_status;
  auto watch = [&](std::optional<uint64_t> from, std::vector<v1::PoseUpdate>* out,
                   grpc::Status* status) {
    grpc::ClientContext context;
    v1::WatchSessionRequest request;
    request.set_session_id(id);
    if (from.has_value()) request.set_from_frame(*from);
    auto reader = harness.stub().WatchSession(&context, request);
    v1::PoseUpdate update;
    while (reader->Read(&update)) out->push_back(update);
    *status = reader->Finish();
  };
  std::thread live_thread(watch, std::nullopt, &live, &live_status);
  std::thread history_thread(watch, std::optional<uint64_t>(1), &with_history, &history_status);
  // Frames sent before the watchers are registered would not be "later".
  ASSERT_TRUE(PollUntil([&] { return SessionInfoOf(harness.stub(), id).num_watchers() == 2; }));
  for (int i = 3; i < 7; ++i) ASSERT_FALSE(track.Send(SampleFrame(id, i)).has_error());
  EXPECT_TRUE(track.Finish().ok());

  grpc::ClientContext context;
  v1::CloseSessionRequest close;
  close.set_session_id(id);
  v1::CloseSessionResponse closed;
  ASSERT_TRUE(harness.stub().CloseSession(&context, close, &closed).ok());
  live_thread.join();
  history_thread.join();

  EXPECT_TRUE(live_status.ok()) << live_status.error_message();
  ASSERT_EQ(live.size(), 4u);
  for (size_t k = 0; k < live.size(); ++k) {
    EXPECT_EQ(live[k].frame_index(), 3 + k);
    EXPECT_FALSE(live[k].replayed());
  }
  EXPECT_TRUE(history_status.ok()) << history_status.error_message();
  ASSERT_EQ(with_history.size(), 6u);  // 1, 2 from history, then 3..6
  for (size_t k = 0; k < with_history.size(); ++k) {
    EXPECT_EQ(with_history[k].frame_index(), 1 + k);
    EXPECT_EQ(with_history[k].replayed(), k < 2);
  }
  EXPECT_EQ(closed.session().frames_processed(), 7u);
}

TEST(VoService, GetTrajectoryReturnsEveryPoseAndText) {
  ServiceHarness harness;
  const std::string id = CreateSampleSession(harness.stub());
  const std::vector<Rigid3d> reference = ReferencePoses(4);
  SyncTrack track(harness.stub());
  for (int i = 0; i < 4; ++i) ASSERT_FALSE(track.Send(SampleFrame(id, i)).has_error());
  EXPECT_TRUE(track.Finish().ok());

  grpc::ClientContext context;
  v1::GetTrajectoryRequest request;
  request.set_session_id(id);
  request.set_text_format(v1::TRAJECTORY_FORMAT_KITTI);
  v1::GetTrajectoryResponse response;
  ASSERT_TRUE(harness.stub().GetTrajectory(&context, request, &response).ok());
  ASSERT_EQ(response.poses_size(), 4);
  for (int i = 0; i < 4; ++i) {
    EXPECT_EQ(response.poses(i).frame_index(), static_cast<uint64_t>(i));
    ExpectSamePose(response.poses(i).world_from_cam(), reference[i]);
  }
  Trajectory expected;
  for (int i = 0; i < 4; ++i) {
    expected.push_back(StampedPose{Sample().timestamps_ns()[i] * 1e-9, reference[i]});
  }
  EXPECT_EQ(response.text(), FormatTrajectory(expected, TrajectoryFormat::kKitti));
}

TEST(VoService, ClosedSessionEndsItsStream) {
  ServiceHarness harness;
  const std::string id = CreateSampleSession(harness.stub());
  SyncTrack track(harness.stub());
  ASSERT_FALSE(track.Send(SampleFrame(id, 0)).has_error());
  {
    grpc::ClientContext context;
    v1::CloseSessionRequest close;
    close.set_session_id(id);
    v1::CloseSessionResponse closed;
    ASSERT_TRUE(harness.stub().CloseSession(&context, close, &closed).ok());
    EXPECT_EQ(closed.session().frames_processed(), 1u);
  }
  ASSERT_TRUE(track.Write(SampleFrame(id, 1)));
  const grpc::Status status = track.Finish();
  EXPECT_EQ(status.error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_THAT(status.error_message(), HasSubstr("was closed"));
  EXPECT_EQ(harness.registry().size(), 0u);
}

TEST(VoService, DrainingRefusesNewWorkAndEndsStreamsAfterTheirAnswers) {
  ServiceHarness harness;
  const std::string id = CreateSampleSession(harness.stub());
  SyncTrack track(harness.stub());
  ASSERT_FALSE(track.Send(SampleFrame(id, 0)).has_error());
  // Two frames on their way when the drain starts.
  ASSERT_TRUE(track.Write(SampleFrame(id, 1)));
  ASSERT_TRUE(track.Write(SampleFrame(id, 2)));
  harness.registry().StartDraining();
  harness.service().StartDraining();

  {
    grpc::ClientContext context;
    v1::CreateSessionResponse response;
    EXPECT_EQ(
        harness.stub().CreateSession(&context, SampleSessionRequest(), &response).error_code(),
        grpc::StatusCode::UNAVAILABLE);
  }
  {
    SyncTrack late(harness.stub());
    late.Write(SampleFrame(id, 5));
    EXPECT_EQ(late.Finish().error_code(), grpc::StatusCode::UNAVAILABLE);
  }
  // Whichever of them the server had read are answered; then UNAVAILABLE.
  int answered = 0;
  v1::PoseUpdate update;
  while (track.Read(&update)) {
    EXPECT_EQ(update.frame_index(), static_cast<uint64_t>(1 + answered));
    EXPECT_FALSE(update.has_error());
    ++answered;
  }
  const grpc::Status status = track.Finish();
  EXPECT_EQ(status.error_code(), grpc::StatusCode::UNAVAILABLE);
  const v1::SessionInfo info = SessionInfoOf(harness.stub(), id);
  // Every frame the engine processed was answered: nothing read is dropped.
  EXPECT_EQ(static_cast<uint64_t>(answered) + 1, info.frames_processed());
  EXPECT_LE(answered, 2);
}

}  // namespace
}  // namespace vo::server
