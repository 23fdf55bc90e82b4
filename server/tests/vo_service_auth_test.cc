// The service with bearer-token auth on: who may call, who owns a session,
// the per-principal limit, and the maximum Track stream duration.

#include <gmock/gmock.h>
#include <grpcpp/grpcpp.h>
#include <grpcpp/health_check_service_interface.h>
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "absl/strings/match.h"
#include "absl/time/time.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "service_harness.h"
#include "vo_service.h"

namespace vo::server {
namespace {

namespace v1 = ::vo::v1;
using testing::AddToken;
using testing::CreateSampleSession;
using ::testing::ElementsAre;
using ::testing::HasSubstr;
using testing::SampleFrame;
using testing::SampleSessionRequest;
using testing::ServiceHarness;
using testing::SyncTrack;

constexpr char kAlice[] = "alice-token-0123456789";
constexpr char kBob[] = "bob-token-0123456789ab";

testing::HarnessOptions AuthOptions() {
  testing::HarnessOptions options;
  options.tokens_text =
      "# test principals\n"
      "alice alice-token-0123456789\n"
      "bob bob-token-0123456789ab\n";
  options.max_sessions_per_principal = 2;
  return options;
}

grpc::Status Create(v1::VisualOdometry::Stub& stub, const std::string& token,
                    std::string* id = nullptr) {
  grpc::ClientContext context;
  AddToken(&context, token);
  v1::CreateSessionResponse response;
  const grpc::Status status = stub.CreateSession(&context, SampleSessionRequest(), &response);
  if (id != nullptr) *id = response.session_id();
  return status;
}

grpc::Status List(v1::VisualOdometry::Stub& stub, const std::string& token,
                  std::vector<std::string>* ids = nullptr) {
  grpc::ClientContext context;
  AddToken(&context, token);
  v1::ListSessionsResponse response;
  const grpc::Status status = stub.ListSessions(&context, v1::ListSessionsRequest(), &response);
  if (ids != nullptr) {
    for (const v1::SessionInfo& info : response.sessions()) ids->push_back(info.session_id());
  }
  return status;
}

grpc::Status GetTrajectory(v1::VisualOdometry::Stub& stub, const std::string& token,
                           const std::string& id) {
  grpc::ClientContext context;
  AddToken(&context, token);
  v1::GetTrajectoryRequest request;
  request.set_session_id(id);
  v1::GetTrajectoryResponse response;
  return stub.GetTrajectory(&context, request, &response);
}

grpc::Status Close(v1::VisualOdometry::Stub& stub, const std::string& token,
                   const std::string& id) {
  grpc::ClientContext context;
  AddToken(&context, token);
  v1::CloseSessionRequest request;
  request.set_session_id(id);
  v1::CloseSessionResponse response;
  return stub.CloseSession(&context, request, &response);
}

grpc::Status Watch(v1::VisualOdometry::Stub& stub, const std::string& token,
                   const std::string& id) {
  grpc::ClientContext context;
  AddToken(&context, token);
  v1::WatchSessionRequest request;
  request.set_session_id(id);
  std::unique_ptr<grpc::ClientReader<v1::PoseUpdate>> reader = stub.WatchSession(&context, request);
  v1::PoseUpdate update;
  EXPECT_FALSE(reader->Read(&update));  // refused before any pose
  return reader->Finish();
}

grpc::Status TrackOneFrame(v1::VisualOdometry::Stub& stub, const std::string& token,
                           const std::string& id) {
  SyncTrack track(stub, token);
  track.Write(SampleFrame(id, 0));  // may fail once the server has refused the stream
  return track.Finish();
}

TEST(VoServiceAuth, CallsWithoutAKnownTokenAreUnauthenticated) {
  ServiceHarness harness(AuthOptions());
  v1::VisualOdometry::Stub& stub = harness.stub();
  std::string id;
  ASSERT_TRUE(Create(stub, kAlice, &id).ok());
  for (const std::string& token : {std::string(), std::string("not-a-known-token-at-all")}) {
    SCOPED_TRACE(token.empty() ? "no token" : "unknown token");
    const grpc::Status create = Create(stub, token);
    EXPECT_EQ(create.error_code(), grpc::StatusCode::UNAUTHENTICATED);
    EXPECT_EQ(List(stub, token).error_code(), grpc::StatusCode::UNAUTHENTICATED);
    EXPECT_EQ(GetTrajectory(stub, token, id).error_code(), grpc::StatusCode::UNAUTHENTICATED);
    EXPECT_EQ(Close(stub, token, id).error_code(), grpc::StatusCode::UNAUTHENTICATED);
    EXPECT_EQ(Watch(stub, token, id).error_code(), grpc::StatusCode::UNAUTHENTICATED);
    EXPECT_EQ(TrackOneFrame(stub, token, id).error_code(), grpc::StatusCode::UNAUTHENTICATED);
    // The message says what is missing, never which token was presented.
    if (!token.empty()) {
      EXPECT_THAT(create.error_message(), ::testing::Not(HasSubstr(token)));
    }
  }
  {
    grpc::ClientContext context;
    context.AddMetadata("authorization", std::string("Basic ") + kAlice);
    v1::ListSessionsResponse response;
    EXPECT_EQ(stub.ListSessions(&context, v1::ListSessionsRequest(), &response).error_code(),
              grpc::StatusCode::UNAUTHENTICATED);
  }
  // Nothing was created, closed or tracked by the refused calls.
  EXPECT_EQ(harness.registry().size(), 1u);
  EXPECT_EQ(GetTrajectory(stub, kAlice, id).error_code(), grpc::StatusCode::OK);
}

TEST(VoServiceAuth, HealthNeedsNoToken) {
  // Process-wide switch; this test binary builds its servers after it.
  grpc::EnableDefaultHealthCheckService(true);
  ServiceHarness harness(AuthOptions());
  // The harness's in-process channel reaches the health service too.
  std::shared_ptr<grpc::Channel> channel = harness.channel();
  auto health = grpc::health::v1::Health::NewStub(channel);
  grpc::ClientContext context;
  grpc::health::v1::HealthCheckResponse response;
  const grpc::Status status =
      health->Check(&context, grpc::health::v1::HealthCheckRequest(), &response);
  EXPECT_TRUE(status.ok()) << status.error_message();
  EXPECT_EQ(response.status(), grpc::health::v1::HealthCheckResponse::SERVING);
}

TEST(VoServiceAuth, OtherPrincipalsArePermissionDenied) {
  ServiceHarness harness(AuthOptions());
  v1::VisualOdometry::Stub& stub = harness.stub();
  std::string id;
  ASSERT_TRUE(Create(stub, kAlice, &id).ok());
  {
    SyncTrack track(stub, kAlice);
    EXPECT_EQ(track.Send(SampleFrame(id, 0)).frame_index(), 0u);
    EXPECT_TRUE(track.Finish().ok());
  }
  const grpc::Status track = TrackOneFrame(stub, kBob, id);
  EXPECT_EQ(track.error_code(), grpc::StatusCode::PERMISSION_DENIED);
  EXPECT_THAT(track.error_message(), HasSubstr("belongs to another principal"));
  EXPECT_EQ(Watch(stub, kBob, id).error_code(), grpc::StatusCode::PERMISSION_DENIED);
  EXPECT_EQ(GetTrajectory(stub, kBob, id).error_code(), grpc::StatusCode::PERMISSION_DENIED);
  EXPECT_EQ(Close(stub, kBob, id).error_code(), grpc::StatusCode::PERMISSION_DENIED);

  // Bob's attempts left alice's session untouched: one frame, still open.
  ASSERT_EQ(harness.registry().size(), 1u);
  EXPECT_EQ(harness.registry().List().front()->trajectory().size(), 1u);
  // Alice's stream unbinds in its reactor's OnDone, which gRPC may run just
  // after her client has the final status (seen once in CI: still 1 here).
  EXPECT_TRUE(testing::PollUntil([&] {
    return harness.registry().List().front()->Info().num_track_streams == 0;
  })) << "alice's finished stream is still bound";
  EXPECT_TRUE(Close(stub, kAlice, id).ok());
  EXPECT_EQ(harness.registry().size(), 0u);
}

TEST(VoServiceAuth, ListSessionsShowsOnlyTheCallersSessions) {
  ServiceHarness harness(AuthOptions());
  v1::VisualOdometry::Stub& stub = harness.stub();
  std::string alice1, alice2, bob1;
  ASSERT_TRUE(Create(stub, kAlice, &alice1).ok());
  ASSERT_TRUE(Create(stub, kBob, &bob1).ok());
  ASSERT_TRUE(Create(stub, kAlice, &alice2).ok());
  std::vector<std::string> alice_sees, bob_sees;
  ASSERT_TRUE(List(stub, kAlice, &alice_sees).ok());
  ASSERT_TRUE(List(stub, kBob, &bob_sees).ok());
  EXPECT_THAT(alice_sees, ElementsAre(alice1, alice2));  // oldest first
  EXPECT_THAT(bob_sees, ElementsAre(bob1));
}

TEST(VoServiceAuth, PerPrincipalLimitIsResourceExhaustedAndOthersAreUnaffected) {
  ServiceHarness harness(AuthOptions());  // 2 per principal, 8 in all
  v1::VisualOdometry::Stub& stub = harness.stub();
  std::string first;
  ASSERT_TRUE(Create(stub, kAlice, &first).ok());
  ASSERT_TRUE(Create(stub, kAlice).ok());
  const grpc::Status third = Create(stub, kAlice);
  EXPECT_EQ(third.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  EXPECT_THAT(third.error_message(), HasSubstr("--max_sessions_per_principal"));
  // Bob still has his own two.
  EXPECT_TRUE(Create(stub, kBob).ok());
  EXPECT_TRUE(Create(stub, kBob).ok());
  EXPECT_EQ(Create(stub, kBob).error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  // Closing one of alice's frees a slot for alice.
  ASSERT_TRUE(Close(stub, kAlice, first).ok());
  EXPECT_TRUE(Create(stub, kAlice).ok());
  EXPECT_EQ(harness.registry().size(), 4u);
}

TEST(VoServiceAuth, AuthOffIsOneAnonymousPrincipalWithoutAPerPrincipalLimit) {
  testing::HarnessOptions options;
  options.max_sessions_per_principal = 0;  // what VoServer passes with auth off
  ServiceHarness harness(options);
  v1::VisualOdometry::Stub& stub = harness.stub();
  std::string id;
  for (int i = 0; i < 3; ++i) ASSERT_TRUE(Create(stub, "", &id).ok());
  // A token is ignored when auth is off.
  std::vector<std::string> ids;
  ASSERT_TRUE(List(stub, kAlice, &ids).ok());
  EXPECT_EQ(ids.size(), 3u);
  EXPECT_TRUE(GetTrajectory(stub, "", id).ok());
  EXPECT_TRUE(Close(stub, "", id).ok());
}

TEST(VoService, TrackStreamOlderThanTheMaximumIsDeadlineExceededAndTheSessionResumes) {
  testing::HarnessOptions options;
  options.max_stream_duration = absl::Seconds(1);
  ServiceHarness harness(options);
  v1::VisualOdometry::Stub& stub = harness.stub();
  const std::string id = CreateSampleSession(stub);
  {
    SyncTrack track(stub);
    EXPECT_EQ(track.Send(SampleFrame(id, 0)).frame_index(), 0u);
    // Send nothing more: the server ends the stream at its maximum age.
    v1::PoseUpdate extra;
    EXPECT_FALSE(track.Read(&extra));
    const grpc::Status status = track.Finish();
    EXPECT_EQ(status.error_code(), grpc::StatusCode::DEADLINE_EXCEEDED);
    EXPECT_THAT(status.error_message(), HasSubstr("--max_stream_duration_s"));
  }
  // The session is still there and a new stream goes on where it stopped.
  SyncTrack resumed(stub);
  const v1::PoseUpdate next = resumed.Send(SampleFrame(id, 1));
  EXPECT_EQ(next.frame_index(), 1u);
  EXPECT_FALSE(next.replayed());
  EXPECT_FALSE(next.has_error());
  // This stream has the same limit; on a loaded machine it may reach it.
  const grpc::Status end = resumed.Finish();
  EXPECT_TRUE(end.ok() || end.error_code() == grpc::StatusCode::DEADLINE_EXCEEDED)
      << end.error_message();
  EXPECT_EQ(harness.registry().List().front()->trajectory().size(), 2u);
}

TEST(VoService, UnboundTrackStreamWithNoFrameIsDeadlineExceededAtTheMaximumAge) {
  testing::HarnessOptions options;
  options.max_stream_duration = absl::Seconds(1);
  ServiceHarness harness(options);
  v1::VisualOdometry::Stub& stub = harness.stub();
  const std::string id = CreateSampleSession(stub);
  const absl::Time start = absl::Now();
  {
    grpc::ClientContext context;
    // Only so a server that never ends the stream fails the test instead of
    // hanging it; the message below tells the two deadlines apart.
    context.set_deadline(absl::ToChronoTime(start + absl::Seconds(30)));
    auto stream = stub.Track(&context);
    v1::PoseUpdate update;
    EXPECT_FALSE(stream->Read(&update));  // the server ends it; nothing was sent
    const grpc::Status status = stream->Finish();
    const absl::Duration age = absl::Now() - start;
    EXPECT_EQ(status.error_code(), grpc::StatusCode::DEADLINE_EXCEEDED);
    EXPECT_THAT(status.error_message(), HasSubstr("--max_stream_duration_s"));
    EXPECT_GE(age, absl::Seconds(1));
    EXPECT_LT(age, absl::Seconds(10));
  }
  // The reactor is gone (a stream that was never bound counts nowhere else),
  // and the server still tracks.
  EXPECT_TRUE(testing::PollUntil([&] {
    return absl::StrContains(harness.metrics().RenderPrometheus(),
                             "vo_streams_active{method=\"Track\"} 0\n");
  }));
  SyncTrack track(stub);
  const v1::PoseUpdate first = track.Send(SampleFrame(id, 0));
  EXPECT_EQ(first.frame_index(), 0u);
  EXPECT_FALSE(first.has_error());
  const grpc::Status end = track.Finish();
  EXPECT_TRUE(end.ok() || end.error_code() == grpc::StatusCode::DEADLINE_EXCEEDED)
      << end.error_message();
  EXPECT_EQ(harness.registry().List().front()->trajectory().size(), 1u);
}

}  // namespace
}  // namespace vo::server
