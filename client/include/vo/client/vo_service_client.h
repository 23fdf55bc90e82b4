#ifndef VO_CLIENT_VO_SERVICE_CLIENT_H_
#define VO_CLIENT_VO_SERVICE_CLIENT_H_

#include <grpcpp/channel.h>
#include <grpcpp/client_context.h>
#include <grpcpp/security/credentials.h>
#include <grpcpp/support/status.h>

#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "vo/core/options.h"
#include "vo/core/rigid3.h"
#include "vo/core/stereo_rig.h"
#include "vo/core/trajectory_io.h"
#include "vo/v1/visual_odometry.grpc.pb.h"

namespace vo::client {

struct ChannelOptions {
  std::string target = "127.0.0.1:50051";  // HOST:PORT or any gRPC target URI
  // Null: plaintext. grpc::SslCredentials for TLS (and mutual TLS).
  std::shared_ptr<grpc::ChannelCredentials> credentials;
  // Non-empty: every call on the channel carries `authorization: Bearer
  // <bearer_token>` (an interceptor adds it, so streams, reconnects and
  // health checks all do). Sent as given, so use TLS off loopback.
  std::string bearer_token;
  // GetTrajectory of a long session can exceed gRPC's 4 MiB default.
  int max_receive_message_bytes = 64 << 20;
  // TLS only: the name the server's certificate must carry, when it is not
  // the host of `target`. A redirect to a session's owner (an IP address)
  // sets it to the original target's host, so the owner must present the
  // same certificate as the address the client was configured with.
  std::string ssl_target_name;
};

// Session affinity (several vo_server replicas behind one address):
// every call about a session carries its id in request metadata
// kSessionMetadataKey, so a proxy can hash on it. A replica that does not
// hold a session another replica owns answers UNAVAILABLE with the owner's
// HOST:PORT in trailing metadata kOwnerMetadataKey; VoServiceClient then
// reconnects to the owner by itself, at most kMaxOwnerRedirects times per
// call (or per StreamFrames), and keeps using the owner for that session.
inline constexpr char kSessionMetadataKey[] = "x-vo-session";
inline constexpr char kOwnerMetadataKey[] = "x-vo-owner";
inline constexpr int kMaxOwnerRedirects = 3;

// Adds kSessionMetadataKey to a call's request metadata (before it starts).
void AddSessionMetadata(const std::string& session_id, grpc::ClientContext* context);
// The owner a finished call was redirected to: kOwnerMetadataKey from its
// trailing metadata when `status` is UNAVAILABLE, else nullopt.
std::optional<std::string> RedirectOwner(const grpc::ClientContext& context,
                                         const grpc::Status& status);

// A gRPC channel to vo_server with keepalive tuned so a dead link is
// noticed within ~15 s (ping after 10 s of silence, 5 s to answer; the
// server permits these pings).
std::shared_ptr<grpc::Channel> MakeVoChannel(const ChannelOptions& options);

// What CreateSession needs. Exactly one of `rig` and `raw` is set.
struct SessionSpec {
  std::optional<StereoRig> rig;             // rectified input
  std::optional<RawStereoCalibration> raw;  // raw input: the server rectifies
  StereoOdometryOptions options;            // sent in full
  std::optional<Rigid3d> world_from_cam0;
  std::string label;
};

struct CreatedSession {
  std::string id;
  StereoRig rig;  // the rectified rig the server's engine runs on
  vo::v1::ServerLimits limits;
  vo::v1::OdometryOptions resolved_options;
};

// The unary calls of vo.v1.VisualOdometry and the standard health check,
// with absl::Status results. Thread-safe (the stub is). Streaming lives in
// stream_client.h.
class VoServiceClient {
 public:
  // Without ChannelOptions the client cannot open a channel to a session's
  // owner: redirects are then returned as the UNAVAILABLE they are.
  explicit VoServiceClient(std::shared_ptr<grpc::Channel> channel);
  // Redirects use `options` (credentials, token, limits) with the owner as
  // target.
  VoServiceClient(std::shared_ptr<grpc::Channel> channel, ChannelOptions options);
  static std::unique_ptr<VoServiceClient> Connect(const ChannelOptions& options);

  absl::StatusOr<CreatedSession> CreateSession(const SessionSpec& spec,
                                               absl::Duration timeout = absl::Seconds(30));
  absl::StatusOr<vo::v1::SessionInfo> CloseSession(const std::string& session_id,
                                                   absl::Duration timeout = absl::Seconds(10));
  absl::StatusOr<std::vector<vo::v1::SessionInfo>> ListSessions(
      absl::Duration timeout = absl::Seconds(10));
  // Poses of a session; `text_format` also asks for KITTI/TUM text.
  absl::StatusOr<vo::v1::GetTrajectoryResponse> GetTrajectory(
      const std::string& session_id,
      vo::v1::TrajectoryFormat text_format = vo::v1::TRAJECTORY_FORMAT_UNSPECIFIED,
      absl::Duration timeout = absl::Seconds(30));
  // grpc.health.v1 Check of `service` ("" = the whole server): the serving
  // status name ("SERVING", "NOT_SERVING", ...), or the RPC error
  // (UNAVAILABLE when nothing listens).
  absl::StatusOr<std::string> CheckHealth(const std::string& service = "",
                                          absl::Duration timeout = absl::Seconds(5));

  // Follows a session (WatchSession), calling `on_pose` for every pose in
  // frame order, until the session ends or `on_pose` returns false. Returns
  // OK in both cases, else the stream's error (NOT_FOUND, UNAVAILABLE, ...).
  // Blocks the calling thread.
  absl::Status Watch(const std::string& session_id, std::optional<uint64_t> from_frame,
                     const std::function<bool(const vo::v1::PoseUpdate&)>& on_pose);

  vo::v1::VisualOdometry::Stub* stub() { return stub_.get(); }
  const std::shared_ptr<grpc::Channel>& channel() const { return channel_; }

  // The stub for calls about `session_id`: the owner's after a redirect,
  // else stub(). Shared so a redirect by another thread cannot free it under
  // a call in progress.
  std::shared_ptr<vo::v1::VisualOdometry::Stub> StubForSession(const std::string& session_id);
  // Where calls about `session_id` go: the owner's address after a
  // redirect, else empty (the channel's own target).
  std::string RedirectedTarget(const std::string& session_id) const;
  // Sends later calls about `session_id` to `owner` (a new channel with this
  // client's ChannelOptions) and returns true, unless `*redirects` already
  // reached kMaxOwnerRedirects, `owner` is where the calls already go, or
  // there are no ChannelOptions. Increments `*redirects`; logs at WARNING.
  bool FollowOwner(const std::string& session_id, const std::string& owner, int* redirects);

 private:
  struct Route {
    std::string target;
    std::shared_ptr<vo::v1::VisualOdometry::Stub> stub;
  };

  std::shared_ptr<grpc::Channel> channel_;
  std::shared_ptr<vo::v1::VisualOdometry::Stub> stub_;
  std::optional<ChannelOptions> options_;

  mutable std::mutex routes_mu_;
  std::map<std::string, Route> routes_;  // session id -> its owner, after a redirect
};

// The poses of a GetTrajectory answer as a core trajectory (timestamps in
// seconds, as the in-process run writes them).
absl::StatusOr<Trajectory> TrajectoryFromProto(const vo::v1::GetTrajectoryResponse& response);

}  // namespace vo::client

#endif  // VO_CLIENT_VO_SERVICE_CLIENT_H_
