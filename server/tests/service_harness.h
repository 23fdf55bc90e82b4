#ifndef VO_SERVER_TESTS_SERVICE_HARNESS_H_
#define VO_SERVER_TESTS_SERVICE_HARNESS_H_

// Test helpers for the service: an in-process VoService (no network) and
// frames of the repository's KITTI excerpt (tests/data/kitti00_sample).

#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <chrono>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "absl/time/time.h"
#include "auth.h"
#include "metrics.h"
#include "proto_conversion.h"
#include "session_registry.h"
#include "test_support.h"
#include "vo/core/kitti_sequence.h"
#include "vo/v1/visual_odometry.grpc.pb.h"
#include "vo_service.h"
#include "worker_pool.h"

namespace vo::server::testing {

struct HarnessOptions {
  int max_sessions = 8;
  int max_frames_in_flight = 4;
  int64_t max_image_pixels = int64_t{1} << 22;
  // The server's receive limit (vo_server --max_message_bytes).
  int max_message_bytes = 64 << 20;
  int workers = 2;
  // Non-empty: auth on, with this tokens-file text (TokenTable::Parse).
  std::string tokens_text;
  int max_sessions_per_principal = 0;  // 0 = no per-principal limit
  absl::Duration max_stream_duration = absl::ZeroDuration();
  // Session affinity (vo_server --advertise_address, --peer_addresses).
  std::string advertise_address;
  std::vector<std::string> peer_addresses;
};

// VoService on a gRPC server with no port, reached through an in-process
// channel. The engine runs with one thread (results do not depend on it).
class ServiceHarness {
 public:
  explicit ServiceHarness(const HarnessOptions& options = {})
      : pool_(options.workers),
        registry_(RegistryOptions(options), &metrics_, [] { return absl::Now(); }) {
    VoServiceOptions service_options;
    service_options.limits.max_frames_in_flight = options.max_frames_in_flight;
    service_options.limits.max_image_pixels = options.max_image_pixels;
    service_options.limits.max_message_bytes = options.max_message_bytes;
    service_options.engine_defaults.num_threads = 1;
    service_options.max_stream_duration = options.max_stream_duration;
    absl::StatusOr<ReplicaMap> replicas =
        ReplicaMap::Create(options.advertise_address, options.peer_addresses);
    EXPECT_TRUE(replicas.ok()) << replicas.status();
    if (replicas.ok()) service_options.replicas = *std::move(replicas);
    if (!options.tokens_text.empty()) {
      absl::StatusOr<TokenTable> tokens = TokenTable::Parse(options.tokens_text);
      EXPECT_TRUE(tokens.ok()) << tokens.status();
      if (tokens.ok()) {
        service_options.tokens = std::make_shared<const TokenTable>(*std::move(tokens));
      }
    }
    service_ = std::make_unique<VoService>(service_options, &registry_, &pool_, &metrics_);
    grpc::ServerBuilder builder;
    builder.SetMaxReceiveMessageSize(options.max_message_bytes);
    builder.RegisterService(service_.get());
    server_ = builder.BuildAndStart();
    channel_ = server_->InProcessChannel(grpc::ChannelArguments());
    stub_ = vo::v1::VisualOdometry::NewStub(channel_);
  }

  ~ServiceHarness() {
    server_->Shutdown(std::chrono::system_clock::now() + std::chrono::seconds(5));
    server_->Wait();
    pool_.Shutdown();
  }

  static SessionRegistryOptions RegistryOptions(const HarnessOptions& options) {
    SessionRegistryOptions registry;
    registry.max_sessions = options.max_sessions;
    registry.max_sessions_per_principal = options.max_sessions_per_principal;
    registry.idle_timeout = absl::Seconds(300);
    if (!options.advertise_address.empty()) {
      registry.replica_tag = ReplicaTag(options.advertise_address);
    }
    return registry;
  }

  vo::v1::VisualOdometry::Stub& stub() { return *stub_; }
  const std::shared_ptr<grpc::Channel>& channel() const { return channel_; }
  VoService& service() { return *service_; }
  SessionRegistry& registry() { return registry_; }
  Metrics& metrics() { return metrics_; }

 private:
  Metrics metrics_;
  WorkerPool pool_;
  SessionRegistry registry_;
  std::unique_ptr<VoService> service_;
  std::unique_ptr<grpc::Server> server_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<vo::v1::VisualOdometry::Stub> stub_;
};

// The 30-frame KITTI excerpt in the repository.
inline const KittiSequence& Sample() {
  static const KittiSequence* sequence = [] {
    absl::StatusOr<KittiSequence> s =
        KittiSequence::Open(vo::testing::RepoDataDir("kitti00_sample"));
    EXPECT_TRUE(s.ok()) << s.status();
    return new KittiSequence(*std::move(s));
  }();
  return *sequence;
}

inline vo::v1::CreateSessionRequest SampleSessionRequest() {
  vo::v1::CreateSessionRequest request;
  wire::RigToProto(Sample().rig(), request.mutable_calibration()->mutable_rectified());
  return request;
}

inline std::string ReadFile(const std::string& path) {
  absl::StatusOr<std::string> bytes = ReadFileToString(path);
  EXPECT_TRUE(bytes.ok()) << bytes.status();
  return bytes.ok() ? *bytes : std::string();
}

// Frame `index` of the sample as PNG (the files as stored).
inline vo::v1::Frame SampleFrame(const std::string& session_id, int index) {
  vo::v1::Frame frame;
  frame.set_session_id(session_id);
  frame.set_frame_index(static_cast<uint64_t>(index));
  frame.set_timestamp_ns(Sample().timestamps_ns()[index]);
  frame.mutable_left()->set_encoding(vo::v1::IMAGE_ENCODING_PNG);
  frame.mutable_left()->set_data(ReadFile(Sample().LeftImagePath(index)));
  frame.mutable_right()->set_encoding(vo::v1::IMAGE_ENCODING_PNG);
  frame.mutable_right()->set_data(ReadFile(Sample().RightImagePath(index)));
  return frame;
}

// Adds `authorization: Bearer <token>` unless `token` is empty.
inline void AddToken(grpc::ClientContext* context, const std::string& token) {
  if (!token.empty()) context->AddMetadata("authorization", "Bearer " + token);
}

inline std::string CreateSampleSession(vo::v1::VisualOdometry::Stub& stub,
                                       const std::string& token = "") {
  grpc::ClientContext context;
  AddToken(&context, token);
  vo::v1::CreateSessionResponse response;
  const grpc::Status status = stub.CreateSession(&context, SampleSessionRequest(), &response);
  EXPECT_TRUE(status.ok()) << status.error_message();
  return response.session_id();
}

inline vo::v1::SessionInfo SessionInfoOf(vo::v1::VisualOdometry::Stub& stub,
                                         const std::string& id) {
  grpc::ClientContext context;
  vo::v1::ListSessionsResponse response;
  EXPECT_TRUE(stub.ListSessions(&context, vo::v1::ListSessionsRequest(), &response).ok());
  for (const vo::v1::SessionInfo& info : response.sessions()) {
    if (info.session_id() == id) return info;
  }
  ADD_FAILURE() << "session " << id << " not listed";
  return vo::v1::SessionInfo();
}

// A synchronous Track stream: one Write, then its answer.
class SyncTrack {
 public:
  explicit SyncTrack(vo::v1::VisualOdometry::Stub& stub, const std::string& token = "")
      : stream_((AddToken(&context_, token), stub.Track(&context_))) {}

  vo::v1::PoseUpdate Send(const vo::v1::Frame& frame) {
    EXPECT_TRUE(stream_->Write(frame));
    vo::v1::PoseUpdate update;
    EXPECT_TRUE(stream_->Read(&update)) << "no answer to frame " << frame.frame_index();
    return update;
  }
  bool Write(const vo::v1::Frame& frame) { return stream_->Write(frame); }
  bool Read(vo::v1::PoseUpdate* update) { return stream_->Read(update); }

  grpc::Status Finish() {
    stream_->WritesDone();
    vo::v1::PoseUpdate extra;
    while (stream_->Read(&extra)) ++extra_answers_;
    return stream_->Finish();
  }
  int extra_answers() const { return extra_answers_; }

 private:
  grpc::ClientContext context_;
  std::unique_ptr<grpc::ClientReaderWriter<vo::v1::Frame, vo::v1::PoseUpdate>> stream_;
  int extra_answers_ = 0;
};

// Polls `condition` until it holds or `timeout` passes (for state the test
// cannot be told about, like the server having registered a watcher).
template <typename Condition>
bool PollUntil(Condition condition, absl::Duration timeout = absl::Seconds(10)) {
  const absl::Time deadline = absl::Now() + timeout;
  while (absl::Now() < deadline) {
    if (condition()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  return condition();
}

}  // namespace vo::server::testing

#endif  // VO_SERVER_TESTS_SERVICE_HARNESS_H_
