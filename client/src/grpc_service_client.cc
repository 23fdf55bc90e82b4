#include <glog/logging.h>
#include <grpcpp/grpcpp.h>
#include <grpcpp/support/client_interceptor.h>

#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "vo/client/grpc_conversion.h"
#include "vo/client/vo_service_client.h"

namespace vo::client {
namespace {

namespace v1 = ::vo::v1;

// Keepalive, matched with the server (server/src/vo_server.cc): a dead
// Wi-Fi link is noticed within kKeepaliveTimeMs + kKeepaliveTimeoutMs.
constexpr int kKeepaliveTimeMs = 10000;
constexpr int kKeepaliveTimeoutMs = 5000;

// Adds the bearer token to the initial metadata of every call. An
// interceptor rather than call credentials: gRPC only sends call
// credentials over TLS, and a token on a plaintext loopback channel (a
// sidecar, tests) is legitimate.
class BearerTokenInterceptor final : public grpc::experimental::Interceptor {
 public:
  explicit BearerTokenInterceptor(const std::string* header) : header_(header) {}

  void Intercept(grpc::experimental::InterceptorBatchMethods* methods) override {
    if (methods->QueryInterceptionHookPoint(
            grpc::experimental::InterceptionHookPoints::PRE_SEND_INITIAL_METADATA)) {
      methods->GetSendInitialMetadata()->emplace("authorization", *header_);
    }
    methods->Proceed();
  }

 private:
  const std::string* const header_;  // owned by the factory, which the channel keeps
};

class BearerTokenInterceptorFactory final
    : public grpc::experimental::ClientInterceptorFactoryInterface {
 public:
  explicit BearerTokenInterceptorFactory(const std::string& token)
      : header_(absl::StrCat("Bearer ", token)) {}

  grpc::experimental::Interceptor* CreateClientInterceptor(
      grpc::experimental::ClientRpcInfo* /*info*/) override {
    return new BearerTokenInterceptor(&header_);  // gRPC owns and deletes it
  }

 private:
  const std::string header_;
};

void SetDeadline(grpc::ClientContext* context, absl::Duration timeout) {
  context->set_deadline(absl::ToChronoTime(absl::Now() + timeout));
}

// The host of a gRPC target ("host:port", "dns:///host:port", "[v6]:port").
std::string HostOfTarget(absl::string_view target) {
  if (absl::StartsWith(target, "dns:///")) {
    target.remove_prefix(7);
  } else if (absl::StartsWith(target, "dns:")) {
    target.remove_prefix(4);
  }
  if (!target.empty() && target.front() == '[') {
    const size_t close = target.find(']');
    if (close != absl::string_view::npos) return std::string(target.substr(1, close - 1));
  }
  const size_t colon = target.rfind(':');
  // One colon: host:port. More: a bare IPv6 address without a port.
  if (colon != absl::string_view::npos && target.find(':') == colon) {
    target = target.substr(0, colon);
  }
  return std::string(target);
}

// A session id for logs: it is a secret, so only 8 random digits (after the
// replica tag, which all sessions of a replica share).
std::string ShortId(absl::string_view id) {
  const size_t dash = id.rfind('-');
  if (dash != absl::string_view::npos) id.remove_prefix(dash + 1);
  return std::string(id.substr(0, 8));
}

// Runs one unary call about `session_id` (`call(stub, context)`), following
// owner redirects: each attempt gets a fresh context with the full timeout
// and the session metadata.
template <typename Call>
grpc::Status CallForSession(VoServiceClient& client, const std::string& session_id,
                            absl::Duration timeout, const Call& call) {
  int redirects = 0;
  for (;;) {
    grpc::ClientContext context;
    SetDeadline(&context, timeout);
    AddSessionMetadata(session_id, &context);
    const std::shared_ptr<v1::VisualOdometry::Stub> stub = client.StubForSession(session_id);
    const grpc::Status status = call(*stub, &context);
    const std::optional<std::string> owner = RedirectOwner(context, status);
    if (!owner.has_value() || !client.FollowOwner(session_id, *owner, &redirects)) return status;
  }
}

}  // namespace

void AddSessionMetadata(const std::string& session_id, grpc::ClientContext* context) {
  if (!session_id.empty()) context->AddMetadata(kSessionMetadataKey, session_id);
}

std::optional<std::string> RedirectOwner(const grpc::ClientContext& context,
                                         const grpc::Status& status) {
  if (status.error_code() != grpc::StatusCode::UNAVAILABLE) return std::nullopt;
  const auto& trailers = context.GetServerTrailingMetadata();
  const auto it = trailers.find(kOwnerMetadataKey);
  if (it == trailers.end() || it->second.empty()) return std::nullopt;
  return std::string(it->second.data(), it->second.size());
}

std::shared_ptr<grpc::Channel> MakeVoChannel(const ChannelOptions& options) {
  grpc::ChannelArguments args;
  args.SetInt(GRPC_ARG_KEEPALIVE_TIME_MS, kKeepaliveTimeMs);
  args.SetInt(GRPC_ARG_KEEPALIVE_TIMEOUT_MS, kKeepaliveTimeoutMs);
  args.SetInt(GRPC_ARG_KEEPALIVE_PERMIT_WITHOUT_CALLS, 1);
  args.SetInt(GRPC_ARG_HTTP2_MAX_PINGS_WITHOUT_DATA, 0);
  args.SetMaxReceiveMessageSize(options.max_receive_message_bytes);
  // Reconnect quickly after a drop; the stream client adds its own backoff.
  args.SetInt(GRPC_ARG_INITIAL_RECONNECT_BACKOFF_MS, 100);
  args.SetInt(GRPC_ARG_MAX_RECONNECT_BACKOFF_MS, 2000);
  // A connection dropped while CreateSession is on its way (seen in the
  // soak, through its disconnecting proxy) would otherwise fail the whole
  // run. Retrying may leave an orphan session if the first reply was lost;
  // the server evicts it when idle.
  args.SetServiceConfigJSON(
      R"({"methodConfig": [{"name": [{"service": "vo.v1.VisualOdometry", "method": "CreateSession"}],
          "retryPolicy": {"maxAttempts": 4, "initialBackoff": "0.2s", "maxBackoff": "1s",
                          "backoffMultiplier": 2, "retryableStatusCodes": ["UNAVAILABLE"]}}]})");
  if (options.credentials != nullptr && !options.ssl_target_name.empty()) {
    args.SetSslTargetNameOverride(options.ssl_target_name);
  }
  const std::shared_ptr<grpc::ChannelCredentials> credentials =
      options.credentials != nullptr ? options.credentials : grpc::InsecureChannelCredentials();
  if (options.bearer_token.empty()) {
    return grpc::CreateCustomChannel(options.target, credentials, args);
  }
  std::vector<std::unique_ptr<grpc::experimental::ClientInterceptorFactoryInterface>> factories;
  factories.push_back(std::make_unique<BearerTokenInterceptorFactory>(options.bearer_token));
  return grpc::experimental::CreateCustomChannelWithInterceptors(options.target, credentials, args,
                                                                 std::move(factories));
}

VoServiceClient::VoServiceClient(std::shared_ptr<grpc::Channel> channel)
    : channel_(std::move(channel)), stub_(v1::VisualOdometry::NewStub(channel_)) {}

VoServiceClient::VoServiceClient(std::shared_ptr<grpc::Channel> channel, ChannelOptions options)
    : channel_(std::move(channel)),
      stub_(v1::VisualOdometry::NewStub(channel_)),
      options_(std::move(options)) {}

std::unique_ptr<VoServiceClient> VoServiceClient::Connect(const ChannelOptions& options) {
  return std::make_unique<VoServiceClient>(MakeVoChannel(options), options);
}

std::shared_ptr<v1::VisualOdometry::Stub> VoServiceClient::StubForSession(
    const std::string& session_id) {
  std::lock_guard<std::mutex> lock(routes_mu_);
  const auto it = routes_.find(session_id);
  return it != routes_.end() ? it->second.stub : stub_;
}

std::string VoServiceClient::RedirectedTarget(const std::string& session_id) const {
  std::lock_guard<std::mutex> lock(routes_mu_);
  const auto it = routes_.find(session_id);
  return it != routes_.end() ? it->second.target : std::string();
}

bool VoServiceClient::FollowOwner(const std::string& session_id, const std::string& owner,
                                  int* redirects) {
  if (!options_.has_value()) {
    LOG(WARNING) << "session " << ShortId(session_id) << " is owned by " << owner
                 << "; not following: this client was built without ChannelOptions";
    return false;
  }
  if (*redirects >= kMaxOwnerRedirects) {
    LOG(WARNING) << "session " << ShortId(session_id) << " is owned by " << owner
                 << "; not following: already redirected " << *redirects << " times";
    return false;
  }
  std::lock_guard<std::mutex> lock(routes_mu_);
  const auto it = routes_.find(session_id);
  const std::string current = it != routes_.end() ? it->second.target : options_->target;
  if (owner == current) {
    LOG(WARNING) << "session " << ShortId(session_id) << ": " << owner
                 << " names itself as the owner but does not hold the session; not following";
    return false;
  }
  ChannelOptions redirected = *options_;
  redirected.target = owner;
  if (redirected.credentials != nullptr && redirected.ssl_target_name.empty()) {
    // The certificate is checked against the name the user configured, not
    // the owner's (pod) IP address.
    redirected.ssl_target_name = HostOfTarget(options_->target);
  }
  ++*redirects;
  LOG(WARNING) << "session " << ShortId(session_id) << " is owned by another replica: " << current
               << " redirects to " << owner << "; reconnecting there (redirect " << *redirects
               << " of at most " << kMaxOwnerRedirects << ")";
  routes_[session_id] = Route{owner, v1::VisualOdometry::NewStub(MakeVoChannel(redirected))};
  return true;
}

absl::StatusOr<CreatedSession> VoServiceClient::CreateSession(const SessionSpec& spec,
                                                              absl::Duration timeout) {
  v1::CreateSessionRequest request;
  if (spec.rig.has_value() == spec.raw.has_value()) {
    return absl::InvalidArgumentError("SessionSpec needs exactly one of rig and raw");
  }
  if (spec.rig.has_value()) {
    wire::RigToProto(*spec.rig, request.mutable_calibration()->mutable_rectified());
  } else {
    wire::RawCalibrationToProto(*spec.raw, request.mutable_calibration()->mutable_raw());
  }
  wire::OptionsToProto(spec.options, request.mutable_options());
  if (spec.world_from_cam0.has_value()) {
    wire::Rigid3ToProto(*spec.world_from_cam0, request.mutable_world_from_cam0());
  }
  request.set_label(spec.label);
  grpc::ClientContext context;
  SetDeadline(&context, timeout);
  v1::CreateSessionResponse response;
  if (absl::Status s = FromGrpcStatus(stub_->CreateSession(&context, request, &response));
      !s.ok()) {
    return s;
  }
  CreatedSession created;
  created.id = response.session_id();
  absl::StatusOr<StereoRig> rig = wire::RigFromProto(response.rectified_calibration());
  if (!rig.ok()) {
    return absl::InternalError(
        absl::StrCat("server returned a bad rectified calibration: ", rig.status().message()));
  }
  created.rig = *rig;
  created.limits = response.limits();
  created.resolved_options = response.resolved_options();
  return created;
}

absl::StatusOr<v1::SessionInfo> VoServiceClient::CloseSession(const std::string& session_id,
                                                              absl::Duration timeout) {
  v1::CloseSessionRequest request;
  request.set_session_id(session_id);
  v1::CloseSessionResponse response;
  const grpc::Status status = CallForSession(
      *this, session_id, timeout, [&](v1::VisualOdometry::Stub& stub, grpc::ClientContext* c) {
        response.Clear();
        return stub.CloseSession(c, request, &response);
      });
  if (absl::Status s = FromGrpcStatus(status); !s.ok()) return s;
  {
    std::lock_guard<std::mutex> lock(routes_mu_);
    routes_.erase(session_id);  // the session is gone
  }
  return response.session();
}

absl::StatusOr<std::vector<v1::SessionInfo>> VoServiceClient::ListSessions(absl::Duration timeout) {
  grpc::ClientContext context;
  SetDeadline(&context, timeout);
  v1::ListSessionsResponse response;
  if (absl::Status s =
          FromGrpcStatus(stub_->ListSessions(&context, v1::ListSessionsRequest(), &response));
      !s.ok()) {
    return s;
  }
  return std::vector<v1::SessionInfo>(response.sessions().begin(), response.sessions().end());
}

absl::StatusOr<v1::GetTrajectoryResponse> VoServiceClient::GetTrajectory(
    const std::string& session_id, v1::TrajectoryFormat text_format, absl::Duration timeout) {
  v1::GetTrajectoryRequest request;
  request.set_session_id(session_id);
  request.set_text_format(text_format);
  v1::GetTrajectoryResponse response;
  const grpc::Status status = CallForSession(
      *this, session_id, timeout, [&](v1::VisualOdometry::Stub& stub, grpc::ClientContext* c) {
        response.Clear();
        return stub.GetTrajectory(c, request, &response);
      });
  if (absl::Status s = FromGrpcStatus(status); !s.ok()) return s;
  return response;
}

absl::StatusOr<std::string> VoServiceClient::CheckHealth(const std::string& service,
                                                         absl::Duration timeout) {
  auto health = grpc::health::v1::Health::NewStub(channel_);
  grpc::health::v1::HealthCheckRequest request;
  request.set_service(service);
  grpc::ClientContext context;
  SetDeadline(&context, timeout);
  grpc::health::v1::HealthCheckResponse response;
  if (absl::Status s = FromGrpcStatus(health->Check(&context, request, &response)); !s.ok()) {
    return s;
  }
  return grpc::health::v1::HealthCheckResponse::ServingStatus_Name(response.status());
}

absl::Status VoServiceClient::Watch(const std::string& session_id,
                                    std::optional<uint64_t> from_frame,
                                    const std::function<bool(const v1::PoseUpdate&)>& on_pose) {
  v1::WatchSessionRequest request;
  request.set_session_id(session_id);
  if (from_frame.has_value()) request.set_from_frame(*from_frame);
  int redirects = 0;
  for (;;) {
    grpc::ClientContext context;
    AddSessionMetadata(session_id, &context);
    const std::shared_ptr<v1::VisualOdometry::Stub> stub = StubForSession(session_id);
    std::unique_ptr<grpc::ClientReader<v1::PoseUpdate>> reader =
        stub->WatchSession(&context, request);
    v1::PoseUpdate update;
    bool stopped = false;
    bool any = false;
    while (reader->Read(&update)) {
      any = true;
      if (!on_pose(update)) {
        stopped = true;
        context.TryCancel();
        break;
      }
    }
    // Drain what is left after a cancel; Finish needs every message read.
    while (stopped && reader->Read(&update)) {
    }
    const grpc::Status status = reader->Finish();
    if (stopped) return absl::OkStatus();
    // A redirect comes before any pose; after poses, a retry would repeat them.
    const std::optional<std::string> owner = RedirectOwner(context, status);
    if (!any && owner.has_value() && FollowOwner(session_id, *owner, &redirects)) continue;
    return FromGrpcStatus(status);
  }
}

absl::StatusOr<Trajectory> TrajectoryFromProto(const v1::GetTrajectoryResponse& response) {
  Trajectory trajectory;
  trajectory.reserve(response.poses_size());
  for (const v1::PoseUpdate& update : response.poses()) {
    absl::StatusOr<Rigid3d> pose =
        wire::Rigid3FromProto(update.world_from_cam(), "world_from_cam", wire::Quaternion::kAsSent);
    if (!pose.ok()) return pose.status();
    trajectory.push_back(StampedPose{static_cast<double>(update.timestamp_ns()) * 1e-9, *pose});
  }
  return trajectory;
}

}  // namespace vo::client
