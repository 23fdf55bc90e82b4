#ifndef VO_SERVER_SRC_VO_SERVICE_H_
#define VO_SERVER_SRC_VO_SERVICE_H_

#include <grpcpp/grpcpp.h>

#include <condition_variable>
#include <memory>
#include <mutex>
#include <set>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "auth.h"
#include "checkpoint_store.h"
#include "metrics.h"
#include "session_registry.h"
#include "types.h"
#include "vo/core/options.h"
#include "vo/v1/visual_odometry.grpc.pb.h"
#include "worker_pool.h"

namespace vo::server {

// Trailing metadata of a call for a session another replica owns: that
// replica's advertised HOST:PORT (see VoService::AnswerForMissingSession).
inline constexpr char kOwnerMetadataKey[] = "x-vo-owner";
// The session id: in every client call's request metadata, and in
// CreateSession's response initial metadata, so that a proxy can learn
// session -> replica from the response that created it (HAProxy's
// `stick store-response res.hdr(x-vo-session)`) without parsing protobuf.
inline constexpr char kSessionMetadataKey[] = "x-vo-session";

struct VoServiceOptions {
  StreamLimits limits;
  // Engine defaults a session starts from before the client's options are
  // applied; num_threads is the server's --engine_threads and clients cannot
  // change it.
  StereoOdometryOptions engine_defaults;
  // Wall clock for session activity times.
  Clock clock = [] { return absl::Now(); };
  // Null: no authentication, every call is kAnonymousPrincipal's. Set: every
  // vo.v1 call needs a bearer token from this table (UNAUTHENTICATED
  // otherwise). grpc.health.v1 and reflection are other services and never
  // ask for one, so probes keep working.
  std::shared_ptr<const TokenTable> tokens;
  // A Track stream open this long ends with DEADLINE_EXCEEDED once the
  // frames it has read are answered: the code vo_client (and any gRPC
  // client) treats as "this attempt is over, retry", so a client resumes the
  // session on a new stream. Bounds how long one connection can pin a
  // session and a server thread's attention. Zero: no limit.
  absl::Duration max_stream_duration = absl::ZeroDuration();
  // Set (--checkpoint_dir): sessions are written to disk frame by frame and
  // RestoreCheckpoints() continues them after a restart.
  CheckpointStore* checkpoints = nullptr;
  // Which replica owns a session id (--advertise_address, --peer_addresses);
  // the default is a single replica that owns everything.
  ReplicaMap replicas;
  // With checkpoints in a folder replicas share (and leases on): a call for
  // a session this replica lacks adopts it from its checkpoint once its
  // owner's lease has run out (CheckpointStore::Adopt).
  bool adopt_sessions = false;
};

// A streaming RPC the service can drain on shutdown. The service pins it
// while holding its stream lock (so it cannot finish meanwhile), then drains
// it without that lock.
class DrainableStream {
 public:
  virtual void PinForDrain() = 0;
  virtual void DrainAndUnpin() = 0;

 protected:
  ~DrainableStream() = default;
};

// The vo.v1.VisualOdometry service on gRPC's callback API.
//
// Threading: reactions run on gRPC's callback threads and only do quick work
// (lookups, cheap validation, bookkeeping). Building an engine, decoding and
// tracking run on `pool`. Track is one TrackReactor per stream, WatchSession
// one WatchReactor per stream (track_reactor.h, watch_reactor.h).
//
// Does not own its collaborators; they must outlive the gRPC server that
// serves this service.
class VoService final : public vo::v1::VisualOdometry::CallbackService {
 public:
  VoService(VoServiceOptions options, SessionRegistry* registry, WorkerPool* pool,
            Metrics* metrics);
  ~VoService() override;

  grpc::ServerUnaryReactor* CreateSession(grpc::CallbackServerContext* context,
                                          const vo::v1::CreateSessionRequest* request,
                                          vo::v1::CreateSessionResponse* response) override;
  grpc::ServerBidiReactor<vo::v1::Frame, vo::v1::PoseUpdate>* Track(
      grpc::CallbackServerContext* context) override;
  grpc::ServerWriteReactor<vo::v1::PoseUpdate>* WatchSession(
      grpc::CallbackServerContext* context, const vo::v1::WatchSessionRequest* request) override;
  grpc::ServerUnaryReactor* GetTrajectory(grpc::CallbackServerContext* context,
                                          const vo::v1::GetTrajectoryRequest* request,
                                          vo::v1::GetTrajectoryResponse* response) override;
  grpc::ServerUnaryReactor* ListSessions(grpc::CallbackServerContext* context,
                                         const vo::v1::ListSessionsRequest* request,
                                         vo::v1::ListSessionsResponse* response) override;
  grpc::ServerUnaryReactor* CloseSession(grpc::CallbackServerContext* context,
                                         const vo::v1::CloseSessionRequest* request,
                                         vo::v1::CloseSessionResponse* response) override;

  // Registers every session of options().checkpoints (before serving);
  // returns how many were continued. Sessions that cannot be are logged and
  // left on disk.
  int RestoreCheckpoints();

  // Graceful shutdown, step 1: new sessions and streams get UNAVAILABLE;
  // open Track streams stop reading, answer the frames they have read, and
  // end with UNAVAILABLE; watchers end with UNAVAILABLE.
  void StartDraining();

  // Internal to the reactors.
  const VoServiceOptions& options() const { return options_; }
  Metrics* metrics() const { return metrics_; }
  // The principal of a call: kAnonymousPrincipal with auth off, else the
  // owner of its bearer token, or UNAUTHENTICATED. Never logs the token.
  absl::StatusOr<std::string> Authenticate(const grpc::CallbackServerContext& context) const;
  // The status for a call naming session `id` that the registry does not
  // hold (`not_found`, its NOT_FOUND). Untagged ids and ids with this
  // replica's tag: `not_found` as is. Another known replica's tag:
  // UNAVAILABLE naming the owner, and the owner's address added to
  // `context`'s trailing metadata (kOwnerMetadataKey), so a client retries
  // there (vo_client does by itself). UNAVAILABLE rather than
  // FAILED_PRECONDITION because the session is fine and retrying is the
  // right reaction: every gRPC client retries it, and behind a per-call load
  // balancer a plain retry can reach the owner. An unknown tag: NOT_FOUND
  // that says so. Call before Finish, from the call's own reaction.
  absl::Status AnswerForMissingSession(absl::string_view id, const absl::Status& not_found,
                                       grpc::CallbackServerContext* context) const;
  // The session `session_id` names, for the caller of `context`: every RPC
  // that names a session starts here. UNAUTHENTICATED (Authenticate), the
  // answer for a session this replica lacks (AnswerForMissingSession), or
  // PERMISSION_DENIED for another principal's session. Call from the call's
  // own reaction, before Finish.
  absl::StatusOr<std::shared_ptr<Session>> FindAuthorized(grpc::CallbackServerContext* context,
                                                          absl::string_view session_id) const;

  // The transport-neutral halves of the above, shared with the HTTP API
  // (web_server.h) so both check callers and sessions the same way.
  // `authorization`: the values of the call's authorization header(s).
  absl::StatusOr<std::string> AuthenticateHeaders(
      const std::vector<absl::string_view>& authorization) const;
  // FindAuthorized for an authenticated `principal`; `context` may be null
  // (no trailing metadata for a redirect).
  absl::StatusOr<std::shared_ptr<Session>> FindOwned(absl::string_view principal,
                                                     absl::string_view session_id,
                                                     grpc::CallbackServerContext* context) const;
  // ListSessions' answer for `principal`.
  void ListSessionsOf(absl::string_view principal, vo::v1::ListSessionsResponse* response) const;
  // Stored poses (a TrajectoryStore snapshot) from `from_frame` on, as
  // GetTrajectory sends them. Converts every pose: call off gRPC's threads.
  static void AppendTrajectory(const std::vector<TrajectoryEntry>& entries, uint64_t from_frame,
                               vo::v1::GetTrajectoryResponse* response);
  // False when draining (the stream must finish with UNAVAILABLE).
  bool RegisterStream(DrainableStream* stream);
  // Idempotent. After it returns the service no longer pins `stream`.
  void UnregisterStream(DrainableStream* stream);
  // Blocks until no stream is registered or `deadline` passes; true when
  // all streams are gone.
  bool WaitForStreamsToEnd(absl::Time deadline);

 private:
  // Runs on the pool: everything CreateSession does after the quick checks.
  absl::Status CreateSessionOnWorker(const vo::v1::CreateSessionRequest& request,
                                     const std::string& principal,
                                     grpc::CallbackServerContext* context,
                                     vo::v1::CreateSessionResponse* response);

  // Registers a session read from the checkpoints.
  absl::Status ContinueStored(CheckpointStore::StoredSession& stored) const;
  // The session `id` from another replica's checkpoint: NOT_FOUND when there
  // is none, UNAVAILABLE while its lease is live.
  absl::StatusOr<std::shared_ptr<Session>> Adopt(absl::string_view id) const;

  const VoServiceOptions options_;
  mutable std::mutex adopt_mu_;
  SessionRegistry* const registry_;
  WorkerPool* const pool_;
  Metrics* const metrics_;

  std::mutex streams_mu_;
  std::condition_variable streams_cv_;
  std::set<DrainableStream*> streams_;
  bool draining_ = false;
};

}  // namespace vo::server

#endif  // VO_SERVER_SRC_VO_SERVICE_H_
