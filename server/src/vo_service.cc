#include "vo_service.h"

#include <glog/logging.h>

#include <algorithm>
#include <iterator>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "proto_conversion.h"
#include "session.h"
#include "session_builder.h"
#include "status_conversion.h"
#include "track_reactor.h"
#include "vo/core/stereo_odometry.h"
#include "vo/core/trajectory_io.h"
#include "watch_reactor.h"

namespace vo::server {
namespace {

namespace v1 = ::vo::v1;

// PERMISSION_DENIED unless `principal` owns `session`.
absl::Status CheckOwner(const Session& session, absl::string_view principal) {
  if (session.config().principal == principal) return absl::OkStatus();
  // Said outright rather than NOT_FOUND: ids are 128 random bits, so naming
  // one proves the caller was given it, and the code tells them why.
  return absl::PermissionDeniedError(
      absl::StrCat("session '", session.id(), "' belongs to another principal"));
}

}  // namespace

VoService::VoService(VoServiceOptions options, SessionRegistry* registry, WorkerPool* pool,
                     Metrics* metrics)
    : options_(std::move(options)), registry_(registry), pool_(pool), metrics_(metrics) {}

VoService::~VoService() = default;

absl::StatusOr<std::string> VoService::Authenticate(
    const grpc::CallbackServerContext& context) const {
  std::vector<absl::string_view> values;
  const auto [begin, end] = context.client_metadata().equal_range("authorization");
  for (auto it = begin; it != end; ++it) values.emplace_back(it->second.data(), it->second.size());
  return AuthenticateHeaders(values);
}

absl::StatusOr<std::string> VoService::AuthenticateHeaders(
    const std::vector<absl::string_view>& authorization) const {
  if (options_.tokens == nullptr) return std::string(kAnonymousPrincipal);
  if (authorization.empty()) {
    return absl::UnauthenticatedError(
        "this server requires 'authorization: Bearer <token>' metadata "
        "(vo_client --auth_token_file)");
  }
  // Exactly one header: with two, which one counts would be up to whoever
  // reads them, and a proxy might check a different one than we do.
  if (authorization.size() > 1) {
    return absl::UnauthenticatedError("more than one authorization metadata entry");
  }
  return options_.tokens->Authenticate(authorization.front());
}

absl::Status VoService::AnswerForMissingSession(absl::string_view id, const absl::Status& not_found,
                                                grpc::CallbackServerContext* context) const {
  if (not_found.code() != absl::StatusCode::kNotFound) return not_found;
  const ReplicaMap::Owner owner = options_.replicas.OwnerOf(id);
  switch (owner.kind) {
    case ReplicaMap::Owner::Kind::kSelf:
      return not_found;
    case ReplicaMap::Owner::Kind::kUnknownTag:
      return absl::NotFoundError(absl::StrCat(
          "unknown session id '", id, "': its replica tag ", owner.tag,
          " is neither this replica's (",
          options_.replicas.self_tag().empty() ? std::string("none") : options_.replicas.self_tag(),
          ") nor one of --peer_addresses; the owner may have been replaced"));
    case ReplicaMap::Owner::Kind::kPeer:
      break;
  }
  if (context != nullptr) context->AddTrailingMetadata(kOwnerMetadataKey, owner.address);
  VLOG(1) << "session " << ShortSessionId(id) << " belongs to replica " << owner.tag << " at "
          << owner.address << ": redirecting";
  return absl::UnavailableError(absl::StrCat(
      "session is owned by replica ", owner.tag, " at ", owner.address, ", not by this one (",
      options_.replicas.self_address(), "); reconnect to ", owner.address,
      " (its address is in trailing metadata '", kOwnerMetadataKey, "')"));
}

absl::StatusOr<std::shared_ptr<Session>> VoService::FindAuthorized(
    grpc::CallbackServerContext* context, absl::string_view session_id) const {
  absl::StatusOr<std::string> principal = Authenticate(*context);
  if (!principal.ok()) return principal.status();
  return FindOwned(*principal, session_id, context);
}

absl::StatusOr<std::shared_ptr<Session>> VoService::FindOwned(
    absl::string_view principal, absl::string_view session_id,
    grpc::CallbackServerContext* context) const {
  absl::StatusOr<std::shared_ptr<Session>> session = registry_->Get(session_id);
  if (!session.ok() && options_.checkpoints != nullptr && options_.adopt_sessions) {
    session = Adopt(session_id);
    // A live replica holds it and has a tag of its own: redirect there.
    if (absl::IsUnavailable(session.status()) &&
        options_.replicas.OwnerOf(session_id).kind == ReplicaMap::Owner::Kind::kPeer) {
      return AnswerForMissingSession(session_id, absl::NotFoundError(""), context);
    }
    if (!session.ok() && !absl::IsNotFound(session.status())) return session.status();
  }
  if (!session.ok()) return AnswerForMissingSession(session_id, session.status(), context);
  if (absl::Status s = CheckOwner(**session, principal); !s.ok()) return s;
  return session;
}

void VoService::ListSessionsOf(absl::string_view principal,
                               v1::ListSessionsResponse* response) const {
  for (const std::shared_ptr<Session>& session : registry_->ListOwnedBy(principal)) {
    SessionInfoToProto(session->Info(), response->add_sessions());
  }
}

void VoService::AppendTrajectory(const std::vector<TrajectoryEntry>& entries, uint64_t from_frame,
                                 v1::GetTrajectoryResponse* response) {
  for (const TrajectoryEntry& e : entries) {
    if (e.frame_index >= from_frame) *response->add_poses() = PoseUpdateFromEntry(e, false);
  }
}

bool VoService::RegisterStream(DrainableStream* stream) {
  std::lock_guard<std::mutex> lock(streams_mu_);
  if (draining_) return false;
  streams_.insert(stream);
  return true;
}

void VoService::UnregisterStream(DrainableStream* stream) {
  std::lock_guard<std::mutex> lock(streams_mu_);
  if (streams_.erase(stream) != 0 && streams_.empty()) streams_cv_.notify_all();
}

bool VoService::WaitForStreamsToEnd(absl::Time deadline) {
  std::unique_lock<std::mutex> lock(streams_mu_);
  return streams_cv_.wait_until(lock, absl::ToChronoTime(deadline),
                                [this] { return streams_.empty(); });
}

void VoService::StartDraining() {
  std::vector<DrainableStream*> pinned;
  {
    std::lock_guard<std::mutex> lock(streams_mu_);
    draining_ = true;
    pinned.assign(streams_.begin(), streams_.end());
    for (DrainableStream* s : pinned) s->PinForDrain();
  }
  LOG(INFO) << "draining " << pinned.size() << " open stream(s)";
  for (DrainableStream* s : pinned) s->DrainAndUnpin();
}

grpc::ServerUnaryReactor* VoService::CreateSession(grpc::CallbackServerContext* context,
                                                   const v1::CreateSessionRequest* request,
                                                   v1::CreateSessionResponse* response) {
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
  absl::StatusOr<std::string> principal = Authenticate(*context);
  if (!principal.ok()) {
    LOG(INFO) << "CreateSession refused: " << principal.status();
    metrics_->SessionCreateFailed(principal.status().code());
    reactor->Finish(ToGrpcStatus(principal.status()));
    return reactor;
  }
  if (absl::Status quick = registry_->CheckCapacity(*principal); !quick.ok()) {
    metrics_->SessionCreateFailed(quick.code());
    reactor->Finish(ToGrpcStatus(quick));
    return reactor;
  }
  // Rectification maps and the engine take milliseconds to build: not on a
  // gRPC callback thread.
  pool_->Post([this, context, request, response, reactor, principal = *std::move(principal)] {
    absl::Status status = CreateSessionOnWorker(*request, principal, context, response);
    if (!status.ok()) {
      metrics_->SessionCreateFailed(status.code());
      LOG(INFO) << "CreateSession refused: " << status;
    }
    reactor->Finish(ToGrpcStatus(status));
  });
  return reactor;
}

absl::Status VoService::CreateSessionOnWorker(const v1::CreateSessionRequest& request,
                                              const std::string& principal,
                                              grpc::CallbackServerContext* context,
                                              v1::CreateSessionResponse* response) {
  absl::StatusOr<std::string> id = registry_->NewSessionId();
  if (!id.ok()) return id.status();
  absl::StatusOr<std::shared_ptr<Session>> built =
      BuildSession(request, principal, *id, options_, pool_, metrics_);
  if (!built.ok()) return built.status();
  std::shared_ptr<Session> session = *std::move(built);
  const StereoOdometryOptions& engine_options = session->config().options;
  if (options_.checkpoints != nullptr) {
    if (absl::Status s = options_.checkpoints->AddSession(*id, principal, request); !s.ok()) {
      LOG(ERROR) << "cannot checkpoint a new session: " << s;
      return absl::UnavailableError(
          absl::StrCat("the server cannot write its checkpoint folder: ", s.message()));
    }
    session->EnableCheckpoints(options_.checkpoints);
  }
  if (absl::Status s = registry_->Insert(session); !s.ok()) {
    if (options_.checkpoints != nullptr) options_.checkpoints->RemoveSession(*id);
    return s;
  }

  response->set_session_id(*id);
  // Initial metadata goes out with Finish, which has not run yet.
  context->AddInitialMetadata(kSessionMetadataKey, *id);
  wire::OptionsToProto(engine_options, response->mutable_resolved_options());
  wire::RigToProto(session->config().rig, response->mutable_rectified_calibration());
  v1::ServerLimits* limits = response->mutable_limits();
  limits->set_max_frames_in_flight(
      static_cast<uint32_t>(std::max(1, options_.limits.max_frames_in_flight)));
  limits->set_max_image_pixels(static_cast<uint64_t>(options_.limits.max_image_pixels));
  limits->set_max_message_bytes(static_cast<uint64_t>(options_.limits.max_message_bytes));
  limits->set_session_idle_timeout_s(static_cast<uint32_t>(options_.limits.session_idle_timeout_s));
  LOG(INFO) << "session " << ShortSessionId(*id)
            << " created: " << session->config().input_size.width << "x"
            << session->config().input_size.height
            << (session->config().rectifier.has_value() ? " raw" : " rectified")
            << (session->config().label.empty() ? "" : ", label '" + session->config().label + "'")
            << (principal.empty() ? "" : ", principal '" + principal + "'");
  return absl::OkStatus();
}

absl::Status VoService::ContinueStored(CheckpointStore::StoredSession& stored) const {
  absl::StatusOr<std::shared_ptr<Session>> session =
      BuildSession(stored.request, stored.principal, stored.id, options_, pool_, metrics_);
  if (!session.ok()) return session.status();
  if (absl::Status s = (*session)->RestoreCheckpoint(stored.trajectory, stored.engine_state);
      !s.ok()) {
    return s;
  }
  (*session)->EnableCheckpoints(options_.checkpoints);
  return registry_->Insert(*session);
}

int VoService::RestoreCheckpoints() {
  if (options_.checkpoints == nullptr) return 0;
  int restored = 0;
  for (auto& stored : options_.checkpoints->LoadAll()) {
    if (!stored.ok()) {
      LOG(ERROR) << "not continued: " << stored.status();
      continue;
    }
    if (absl::Status s = ContinueStored(*stored); !s.ok()) {
      LOG(ERROR) << "checkpointed session " << ShortSessionId(stored->id)
                 << " not continued: " << s;
      options_.checkpoints->ForgetSession(stored->id);
      continue;
    }
    LOG(INFO) << "session " << ShortSessionId(stored->id) << " continued from its checkpoint at "
              << stored->trajectory.size() << " frames";
    ++restored;
  }
  return restored;
}

absl::StatusOr<std::shared_ptr<Session>> VoService::Adopt(absl::string_view id) const {
  // One adoption at a time here: two streams of one session arriving
  // together must not both load it. Loading reads the trajectory and builds
  // the engine on this callback thread, once per session and failover,
  // which is cheaper than bouncing the client until a worker did it.
  std::lock_guard<std::mutex> lock(adopt_mu_);
  if (absl::StatusOr<std::shared_ptr<Session>> found = registry_->Get(id); found.ok()) {
    return found;
  }
  const absl::Time start = absl::Now();
  absl::StatusOr<CheckpointStore::StoredSession> stored =
      options_.checkpoints->Adopt(std::string(id));
  if (!stored.ok()) {
    if (!absl::IsNotFound(stored.status())) {
      LOG(WARNING) << "session " << ShortSessionId(id) << " not adopted: " << stored.status();
    }
    return stored.status();
  }
  if (absl::Status s = ContinueStored(*stored); !s.ok()) {
    LOG(ERROR) << "session " << ShortSessionId(id) << " not adopted: " << s;
    options_.checkpoints->ForgetSession(stored->id);
    return absl::UnavailableError(absl::StrCat("cannot continue the session here: ", s.message()));
  }
  metrics_->SessionAdopted();
  LOG(INFO) << "session " << ShortSessionId(id) << " adopted from its checkpoint at "
            << stored->trajectory.size() << " frames (its previous replica's lease had run out; "
            << absl::FormatDuration(absl::Now() - start) << " to load)";
  return registry_->Get(id);
}

grpc::ServerBidiReactor<v1::Frame, v1::PoseUpdate>* VoService::Track(
    grpc::CallbackServerContext* context) {
  return new TrackReactor(this, context, Authenticate(*context));
}

grpc::ServerWriteReactor<v1::PoseUpdate>* VoService::WatchSession(
    grpc::CallbackServerContext* context, const v1::WatchSessionRequest* request) {
  return new WatchReactor(this, context, *request);
}

grpc::ServerUnaryReactor* VoService::GetTrajectory(grpc::CallbackServerContext* context,
                                                   const v1::GetTrajectoryRequest* request,
                                                   v1::GetTrajectoryResponse* response) {
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
  absl::StatusOr<std::shared_ptr<Session>> session = FindAuthorized(context, request->session_id());
  if (!session.ok()) {
    reactor->Finish(ToGrpcStatus(session.status()));
    return reactor;
  }
  std::optional<TrajectoryFormat> format;
  switch (request->text_format()) {
    case v1::TRAJECTORY_FORMAT_UNSPECIFIED:
      break;
    case v1::TRAJECTORY_FORMAT_KITTI:
      format = TrajectoryFormat::kKitti;
      break;
    case v1::TRAJECTORY_FORMAT_TUM:
      format = TrajectoryFormat::kTum;
      break;
    default:
      reactor->Finish(ToGrpcStatus(absl::InvalidArgumentError(absl::StrCat(
          "text_format has unknown value ", static_cast<int>(request->text_format())))));
      return reactor;
  }
  // Thousands of poses to copy and format: on the pool.
  pool_->Post([session = *std::move(session), format, response, reactor] {
    const std::vector<TrajectoryEntry> entries = session->trajectory().Snapshot();
    AppendTrajectory(entries, 0, response);
    if (format.has_value()) {
      Trajectory text_poses;
      for (const TrajectoryEntry& e : entries) {
        text_poses.push_back(StampedPose{e.result.timestamp_ns * 1e-9, e.result.world_from_cam});
      }
      response->set_text(FormatTrajectory(text_poses, *format));
    }
    reactor->Finish(grpc::Status::OK);
  });
  return reactor;
}

grpc::ServerUnaryReactor* VoService::ListSessions(grpc::CallbackServerContext* context,
                                                  const v1::ListSessionsRequest* /*request*/,
                                                  v1::ListSessionsResponse* response) {
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
  absl::StatusOr<std::string> principal = Authenticate(*context);
  if (!principal.ok()) {
    reactor->Finish(ToGrpcStatus(principal.status()));
    return reactor;
  }
  ListSessionsOf(*principal, response);
  reactor->Finish(grpc::Status::OK);
  return reactor;
}

grpc::ServerUnaryReactor* VoService::CloseSession(grpc::CallbackServerContext* context,
                                                  const v1::CloseSessionRequest* request,
                                                  v1::CloseSessionResponse* response) {
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
  // Owner check before removing: owners never change, so a session found
  // here and owned by the caller is still theirs when Remove runs.
  if (absl::StatusOr<std::shared_ptr<Session>> found =
          FindAuthorized(context, request->session_id());
      !found.ok()) {
    reactor->Finish(ToGrpcStatus(found.status()));
    return reactor;
  }
  absl::StatusOr<std::shared_ptr<Session>> session = registry_->Remove(request->session_id());
  if (!session.ok()) {
    reactor->Finish(
        ToGrpcStatus(AnswerForMissingSession(request->session_id(), session.status(), context)));
    return reactor;
  }
  SessionInfoToProto((*session)->Info(), response->mutable_session());
  reactor->Finish(grpc::Status::OK);
  return reactor;
}

}  // namespace vo::server
