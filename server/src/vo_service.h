#ifndef VO_SERVER_SRC_VO_SERVICE_H_
#define VO_SERVER_SRC_VO_SERVICE_H_

#include <condition_variable>
#include <mutex>
#include <set>

#include <grpcpp/grpcpp.h>

#include "absl/time/time.h"
#include "metrics.h"
#include "session_registry.h"
#include "types.h"
#include "vo/core/options.h"
#include "vo/v1/visual_odometry.grpc.pb.h"
#include "worker_pool.h"

namespace vo::server {

struct VoServiceOptions {
  StreamLimits limits;
  // Engine defaults a session starts from before the client's options are
  // applied; num_threads is the server's --engine_threads and clients cannot
  // change it.
  StereoOdometryOptions engine_defaults;
  // Wall clock for session activity times.
  Clock clock = [] { return absl::Now(); };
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
// one WatchReactor per stream (see vo_service.cc).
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

  // Graceful shutdown, step 1: new sessions and streams get UNAVAILABLE;
  // open Track streams stop reading, answer the frames they have read, and
  // end with UNAVAILABLE; watchers end with UNAVAILABLE.
  void StartDraining();

  // Internal to the reactors.
  const VoServiceOptions& options() const { return options_; }
  SessionRegistry* registry() const { return registry_; }
  Metrics* metrics() const { return metrics_; }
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
                                     vo::v1::CreateSessionResponse* response);

  const VoServiceOptions options_;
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
