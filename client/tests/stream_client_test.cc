// StreamFrames against a scripted fake vo.v1 server (in-process channel):
// windowing, resume after a broken stream, retry limits, protocol checks.

#include "vo/client/stream_client.h"

#include <gmock/gmock.h>
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <atomic>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "vo/client/vo_service_client.h"

namespace vo::client {
namespace {

namespace v1 = ::vo::v1;
using ::testing::HasSubstr;

// Tiny frames: the fake server never looks at the pixels.
class CountingSource final : public FrameSource {
 public:
  explicit CountingSource(int n) : n_(n) {}
  int num_frames() const override { return n_; }
  absl::StatusOr<v1::Frame> Load(int index) const override {
    v1::Frame frame;
    frame.set_timestamp_ns(1000 + index);
    frame.mutable_left()->set_encoding(v1::IMAGE_ENCODING_GRAY8);
    frame.mutable_left()->set_width(2);
    frame.mutable_left()->set_height(2);
    frame.mutable_left()->set_data("abcd");
    *frame.mutable_right() = frame.left();
    return frame;
  }

 private:
  const int n_;
};

// The Track() time the fake claims for every frame.
constexpr double kClaimedEngineMs = 500.0;

// A synchronous fake: answers each frame with a pose whose x equals the
// frame index, and follows a script per stream attempt.
class FakeService final : public v1::VisualOdometry::Service {
 public:
  struct Attempt {
    int answer_then_fail = -1;  // answer this many frames, then end with `status`
    grpc::Status status = grpc::Status::OK;
    bool wrong_index = false;  // answer with an index off by one
    int error_frame = -1;      // answer this frame index with a per-frame error
    // Non-empty: end the stream at its first frame with UNAVAILABLE and this
    // address in trailing metadata x-vo-owner (a replica that does not own
    // the session).
    std::string owner = std::string();
  };

  explicit FakeService(std::vector<Attempt> script) : script_(std::move(script)) {}

  grpc::Status Track(grpc::ServerContext* context,
                     grpc::ServerReaderWriter<v1::PoseUpdate, v1::Frame>* stream) override {
    Attempt attempt;
    {
      std::lock_guard<std::mutex> lock(mu_);
      const size_t k = static_cast<size_t>(calls_++);
      if (k < script_.size()) attempt = script_[k];
      const auto session = context->client_metadata().find(kSessionMetadataKey);
      session_metadata_.push_back(
          session == context->client_metadata().end()
              ? std::string()
              : std::string(session->second.data(), session->second.size()));
    }
    int answered = 0;
    v1::Frame frame;
    if (!attempt.owner.empty() && stream->Read(&frame)) {
      context->AddTrailingMetadata(kOwnerMetadataKey, attempt.owner);
      return grpc::Status(grpc::StatusCode::UNAVAILABLE, "owned by " + attempt.owner);
    }
    while (stream->Read(&frame)) {
      if (attempt.answer_then_fail >= 0 && answered == attempt.answer_then_fail) {
        return attempt.status;
      }
      {
        std::lock_guard<std::mutex> lock(mu_);
        received_.push_back(frame.frame_index());
      }
      v1::PoseUpdate update;
      update.set_frame_index(frame.frame_index() + (attempt.wrong_index ? 1 : 0));
      update.set_timestamp_ns(frame.timestamp_ns());
      if (static_cast<int>(frame.frame_index()) == attempt.error_frame) {
        update.mutable_error()->set_code(3);
        update.mutable_error()->set_message("left image is 1x1, calibration expects 2x2");
      } else {
        update.set_state(v1::TRACKING_STATE_TRACKING);
        update.mutable_world_from_cam()->mutable_rotation()->set_w(1.0);
        update.mutable_world_from_cam()->mutable_translation()->set_x(frame.frame_index());
        update.mutable_timings()->set_total_ms(kClaimedEngineMs);
      }
      if (!stream->Write(update)) break;
      ++answered;
    }
    return attempt.answer_then_fail >= 0 ? attempt.status : grpc::Status::OK;
  }

  int calls() {
    std::lock_guard<std::mutex> lock(mu_);
    return calls_;
  }
  void SetScript(std::vector<Attempt> script) {
    std::lock_guard<std::mutex> lock(mu_);
    script_ = std::move(script);
  }
  std::vector<uint64_t> received() {
    std::lock_guard<std::mutex> lock(mu_);
    return received_;
  }
  // x-vo-session of every Track call ("" when missing).
  std::vector<std::string> session_metadata() {
    std::lock_guard<std::mutex> lock(mu_);
    return session_metadata_;
  }

 private:
  std::mutex mu_;
  std::vector<Attempt> script_;
  int calls_ = 0;
  std::vector<uint64_t> received_;
  std::vector<std::string> session_metadata_;
};

class StreamClientTest : public ::testing::Test {
 protected:
  void Serve(std::vector<FakeService::Attempt> script) {
    service_ = std::make_unique<FakeService>(std::move(script));
    grpc::ServerBuilder builder;
    builder.RegisterService(service_.get());
    server_ = builder.BuildAndStart();
    client_ =
        std::make_unique<VoServiceClient>(server_->InProcessChannel(grpc::ChannelArguments()));
  }
  void TearDown() override {
    if (server_) server_->Shutdown();
  }

  StreamOptions FastRetries() {
    StreamOptions options;
    options.initial_backoff = absl::Milliseconds(1);
    options.max_backoff = absl::Milliseconds(4);
    return options;
  }

  std::unique_ptr<FakeService> service_;
  std::unique_ptr<grpc::Server> server_;
  std::unique_ptr<VoServiceClient> client_;
};

TEST_F(StreamClientTest, AnswersEveryFrameInOrder) {
  Serve({});
  CountingSource source(25);
  std::vector<uint64_t> seen;
  StreamOptions options = FastRetries();
  options.on_pose = [&seen](const PoseRecord& pose) { seen.push_back(pose.frame_index); };
  absl::StatusOr<StreamResult> result = StreamFrames(*client_, "s", source, options);
  ASSERT_TRUE(result.ok()) << result.status();
  ASSERT_EQ(result->poses.size(), 25u);
  for (int i = 0; i < 25; ++i) {
    EXPECT_EQ(result->poses[i].frame_index, static_cast<uint64_t>(i));
    EXPECT_EQ(result->poses[i].result.world_from_cam.translation.x(), i);
    EXPECT_EQ(result->poses[i].result.timestamp_ns, 1000 + i);
    EXPECT_EQ(seen[i], static_cast<uint64_t>(i));
  }
  EXPECT_EQ(result->num_reconnects, 0);
  EXPECT_EQ(result->num_frame_errors, 0);
  EXPECT_GT(result->bytes_sent, 25 * 8);
  EXPECT_EQ(service_->calls(), 1);
  // Subtracting the same engine time from every frame keeps their order.
  EXPECT_DOUBLE_EQ(result->added_latency_p50_ms, result->latency_p50_ms - kClaimedEngineMs);
  EXPECT_DOUBLE_EQ(result->added_latency_p99_ms, result->latency_p99_ms - kClaimedEngineMs);
}

TEST_F(StreamClientTest, RejectedFramesDoNotCountAsAddedLatency) {
  Serve({{/*answer_then_fail=*/-1, grpc::Status::OK, /*wrong_index=*/false, /*error_frame=*/0}});
  CountingSource source(1);
  absl::StatusOr<StreamResult> result = StreamFrames(*client_, "s", source, FastRetries());
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->num_frame_errors, 1);
  EXPECT_GT(result->latency_p50_ms, 0.0);
  EXPECT_EQ(result->added_latency_p50_ms, 0.0);
}

// Frame 2 cannot be loaded.
class SourceWithABadFrame final : public FrameSource {
 public:
  int num_frames() const override { return 4; }
  absl::StatusOr<v1::Frame> Load(int index) const override {
    ++loads;
    if (index == 2) return absl::InvalidArgumentError("frame 2: corrupt PNG");
    return CountingSource(4).Load(index);
  }
  mutable int loads = 0;
};

TEST(PreloadFrames, ServesTheSameFramesAndKeepsLoadErrors) {
  SourceWithABadFrame inner;
  absl::StatusOr<std::unique_ptr<FrameSource>> loaded = PreloadFrames(inner, 1 << 20);
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  EXPECT_EQ(inner.loads, 4);
  ASSERT_EQ((*loaded)->num_frames(), 4);
  for (int i : {0, 1, 3}) {
    absl::StatusOr<v1::Frame> frame = (*loaded)->Load(i);
    ASSERT_TRUE(frame.ok()) << frame.status();
    EXPECT_EQ(frame->SerializeAsString(), CountingSource(4).Load(i)->SerializeAsString());
  }
  EXPECT_EQ((*loaded)->Load(2).status().message(), "frame 2: corrupt PNG");
  EXPECT_EQ((*loaded)->Load(4).status().code(), absl::StatusCode::kOutOfRange);
  EXPECT_EQ(inner.loads, 4);  // served from memory
}

TEST(PreloadFrames, RefusesMoreThanTheMemoryLimit) {
  CountingSource inner(100);
  const int64_t one = static_cast<int64_t>(inner.Load(0)->ByteSizeLong());
  absl::StatusOr<std::unique_ptr<FrameSource>> loaded = PreloadFrames(inner, 10 * one);
  EXPECT_EQ(loaded.status().code(), absl::StatusCode::kResourceExhausted);
  EXPECT_THAT(loaded.status().message(), HasSubstr("the first 11 frames"));
  EXPECT_TRUE(PreloadFrames(inner, 100 * one).ok());
}

TEST_F(StreamClientTest, EveryAttemptCarriesTheSessionIdInMetadata) {
  Serve({{/*answer_then_fail=*/3, grpc::Status(grpc::StatusCode::UNAVAILABLE, "link down")}});
  CountingSource source(6);
  absl::StatusOr<StreamResult> result = StreamFrames(*client_, "s-1", source, FastRetries());
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_THAT(service_->session_metadata(), ::testing::ElementsAre("s-1", "s-1"));
}

// Two fake replicas on real loopback ports: the first says the second owns
// the session; the stream follows it without counting a reconnect.
TEST(StreamClientRedirect, FollowsTheOwnerNamedInTrailingMetadata) {
  FakeService owner_service({});
  grpc::ServerBuilder owner_builder;
  int owner_port = 0;
  owner_builder.AddListeningPort("127.0.0.1:0", grpc::InsecureServerCredentials(), &owner_port);
  owner_builder.RegisterService(&owner_service);
  std::unique_ptr<grpc::Server> owner = owner_builder.BuildAndStart();
  ASSERT_GT(owner_port, 0);
  const std::string owner_address = "127.0.0.1:" + std::to_string(owner_port);

  FakeService::Attempt redirect;
  redirect.owner = owner_address;
  FakeService other_service({redirect});
  grpc::ServerBuilder other_builder;
  int other_port = 0;
  other_builder.AddListeningPort("127.0.0.1:0", grpc::InsecureServerCredentials(), &other_port);
  other_builder.RegisterService(&other_service);
  std::unique_ptr<grpc::Server> other = other_builder.BuildAndStart();
  ASSERT_GT(other_port, 0);

  ChannelOptions channel;
  channel.target = "127.0.0.1:" + std::to_string(other_port);
  std::unique_ptr<VoServiceClient> client = VoServiceClient::Connect(channel);
  CountingSource source(10);
  StreamOptions options;
  options.initial_backoff = absl::Hours(1);  // a backoff would hang the test: there is none
  absl::StatusOr<StreamResult> result = StreamFrames(*client, "sid", source, options);
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->num_redirects, 1);
  EXPECT_EQ(result->num_reconnects, 0);
  ASSERT_EQ(result->poses.size(), 10u);
  EXPECT_EQ(client->RedirectedTarget("sid"), owner_address);
  EXPECT_EQ(other_service.calls(), 1);
  EXPECT_EQ(owner_service.calls(), 1);
  EXPECT_THAT(owner_service.session_metadata(), ::testing::ElementsAre("sid"));
  EXPECT_EQ(owner_service.received().size(), 10u);
  other->Shutdown();
  owner->Shutdown();
}

TEST(StreamClientRedirect, GivesUpAfterAFewRedirects) {
  // Two replicas that each name the other as the owner: a loop the client
  // must cut after kMaxOwnerRedirects, then fail like any other UNAVAILABLE.
  FakeService a_service({}), b_service({});
  grpc::ServerBuilder a_builder, b_builder;
  int a_port = 0, b_port = 0;
  a_builder.AddListeningPort("127.0.0.1:0", grpc::InsecureServerCredentials(), &a_port);
  b_builder.AddListeningPort("127.0.0.1:0", grpc::InsecureServerCredentials(), &b_port);
  a_builder.RegisterService(&a_service);
  b_builder.RegisterService(&b_service);
  std::unique_ptr<grpc::Server> a = a_builder.BuildAndStart();
  std::unique_ptr<grpc::Server> b = b_builder.BuildAndStart();
  ASSERT_GT(a_port, 0);
  ASSERT_GT(b_port, 0);
  FakeService::Attempt to_a, to_b;
  to_a.owner = "127.0.0.1:" + std::to_string(a_port);
  to_b.owner = "127.0.0.1:" + std::to_string(b_port);
  a_service.SetScript(std::vector<FakeService::Attempt>(10, to_b));
  b_service.SetScript(std::vector<FakeService::Attempt>(10, to_a));

  ChannelOptions channel;
  channel.target = to_a.owner;
  std::unique_ptr<VoServiceClient> client = VoServiceClient::Connect(channel);
  CountingSource source(4);
  StreamOptions options;
  options.initial_backoff = absl::Milliseconds(1);
  options.max_backoff = absl::Milliseconds(2);
  options.max_reconnects = 2;
  absl::StatusOr<StreamResult> result = StreamFrames(*client, "sid", source, options);
  EXPECT_EQ(result.status().code(), absl::StatusCode::kUnavailable);
  // A -> B -> A -> B (three redirects), then B is retried as a plain
  // UNAVAILABLE until max_reconnects is spent.
  EXPECT_EQ(a_service.calls(), 2);
  EXPECT_EQ(b_service.calls(), 2 + options.max_reconnects);
  a->Shutdown();
  b->Shutdown();
}

TEST_F(StreamClientTest, BrokenStreamResumesFromTheFirstUnansweredFrame) {
  Serve({{/*answer_then_fail=*/7, grpc::Status(grpc::StatusCode::UNAVAILABLE, "link down")}});
  CountingSource source(20);
  absl::StatusOr<StreamResult> result = StreamFrames(*client_, "s", source, FastRetries());
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->num_reconnects, 1);
  ASSERT_EQ(result->poses.size(), 20u);
  for (int i = 0; i < 20; ++i) EXPECT_EQ(result->poses[i].frame_index, static_cast<uint64_t>(i));
  // The second stream started with frame 7: nothing answered was resent,
  // nothing unanswered was skipped.
  const std::vector<uint64_t> received = service_->received();
  ASSERT_EQ(received.size(), 20u);
  for (int i = 0; i < 20; ++i) EXPECT_EQ(received[i], static_cast<uint64_t>(i));
  EXPECT_EQ(service_->calls(), 2);
}

TEST_F(StreamClientTest, PerFrameErrorsAreResultsNotFailures) {
  FakeService::Attempt attempt;
  attempt.error_frame = 3;
  Serve({attempt});
  CountingSource source(6);
  absl::StatusOr<StreamResult> result = StreamFrames(*client_, "s", source, FastRetries());
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->num_frame_errors, 1);
  EXPECT_EQ(result->poses[3].error.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(result->poses[3].error.message(), HasSubstr("calibration expects 2x2"));
  EXPECT_TRUE(result->poses[4].error.ok());
}

TEST_F(StreamClientTest, NotFoundIsNotRetried) {
  Serve({{0, grpc::Status(grpc::StatusCode::NOT_FOUND, "unknown session id 's'")}});
  CountingSource source(5);
  absl::StatusOr<StreamResult> result = StreamFrames(*client_, "s", source, FastRetries());
  EXPECT_EQ(result.status().code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(result.status().message(), HasSubstr("unknown session id"));
  EXPECT_EQ(service_->calls(), 1);
}

TEST_F(StreamClientTest, GivesUpAfterMaxReconnectsWithoutProgress) {
  const FakeService::Attempt down{0, grpc::Status(grpc::StatusCode::UNAVAILABLE, "no route")};
  Serve({down, down, down, down, down});
  CountingSource source(5);
  StreamOptions options = FastRetries();
  options.max_reconnects = 2;
  absl::StatusOr<StreamResult> result = StreamFrames(*client_, "s", source, options);
  EXPECT_EQ(result.status().code(), absl::StatusCode::kUnavailable);
  EXPECT_THAT(result.status().message(), HasSubstr("gave up after 2 failed reconnect attempts"));
  EXPECT_EQ(service_->calls(), 3);
}

TEST_F(StreamClientTest, AnswerForTheWrongFrameIsAProtocolError) {
  FakeService::Attempt attempt;
  attempt.wrong_index = true;
  Serve({attempt});
  CountingSource source(5);
  absl::StatusOr<StreamResult> result = StreamFrames(*client_, "s", source, FastRetries());
  EXPECT_EQ(result.status().code(), absl::StatusCode::kInternal);
  EXPECT_THAT(result.status().message(), HasSubstr("server answered frame 1 but frame 0"));
}

TEST(Percentile, NearestRank) {
  EXPECT_EQ(Percentile({}, 50), 0.0);
  EXPECT_EQ(Percentile({5, 1, 3}, 50), 3.0);
  EXPECT_EQ(Percentile({1, 2, 3, 4}, 50), 2.0);
  std::vector<double> hundred;
  for (int i = 1; i <= 100; ++i) hundred.push_back(i);
  EXPECT_EQ(Percentile(hundred, 99), 99.0);
  EXPECT_EQ(Percentile(hundred, 100), 100.0);
}

TEST(ParseFrameEncoding, KnowsTheThreeEncodings) {
  EXPECT_EQ(*ParseFrameEncoding("png"), FrameEncoding::kPng);
  EXPECT_EQ(*ParseFrameEncoding("raw"), FrameEncoding::kRaw);
  EXPECT_EQ(*ParseFrameEncoding("jpeg"), FrameEncoding::kJpeg);
  EXPECT_THAT(ParseFrameEncoding("bmp").status().message(), HasSubstr("choose png, raw or jpeg"));
}

}  // namespace
}  // namespace vo::client
