#ifndef VO_SERVER_SRC_WATCH_REACTOR_H_
#define VO_SERVER_SRC_WATCH_REACTOR_H_

#include <grpcpp/grpcpp.h>

#include <cstdint>
#include <memory>
#include <string>

#include "absl/status/status.h"
#include "reactor_lifetime.h"
#include "session.h"
#include "vo/v1/visual_odometry.grpc.pb.h"
#include "vo_service.h"

namespace vo::server {

// One per WatchSession stream. Reads the session's trajectory with a cursor,
// so a slow watcher falls behind and catches up without the server
// buffering anything per watcher. The session pins and notifies it after
// each new pose. One write in flight; finishes through ReactorLifetime (OK
// once everything is sent and the session is closed).
class WatchReactor final : public ReactorLifetime<grpc::ServerWriteReactor<vo::v1::PoseUpdate>>,
                           public SessionWatcher {
 public:
  WatchReactor(VoService* service, grpc::CallbackServerContext* context,
               const vo::v1::WatchSessionRequest& request);

  void OnWriteDone(bool ok) override;
  void OnCancel() override;
  void OnDone() override;

  void PinForNotify() override;
  void NotifyAndUnpin() override;

 private:
  // Starts the next write, if there is a pose to send, and takes a pin that
  // Act() releases.
  bool NextWriteLocked();
  void Act(bool write);

  bool IdleLocked() const override { return !write_in_flight_; }
  void StopOutsidePins() override;
  absl::Status DrainStatus() const override;

  VoService* const service_;

  // Guarded by mu_.
  vo::v1::PoseUpdate response_;  // gRPC's between StartWrite and OnWriteDone
  std::shared_ptr<Session> session_;
  uint64_t next_index_ = 0;  // cursor: the next frame index to send
  uint64_t live_from_ = 0;   // poses below this index are history (replayed)
  bool write_in_flight_ = false;
};

}  // namespace vo::server

#endif  // VO_SERVER_SRC_WATCH_REACTOR_H_
