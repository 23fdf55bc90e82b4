#ifndef VO_SERVER_SRC_TRACK_REACTOR_H_
#define VO_SERVER_SRC_TRACK_REACTOR_H_

#include <grpcpp/alarm.h>
#include <grpcpp/grpcpp.h>

#include <cstdint>
#include <deque>
#include <memory>
#include <optional>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "reactor_lifetime.h"
#include "session.h"
#include "vo/v1/visual_odometry.grpc.pb.h"
#include "vo_service.h"

namespace vo::server {

// One per Track stream.
//
// At most one read and one write in flight. A frame read is converted at the
// edge and submitted to its session, which answers it later on a worker
// thread (OnFrameDone). Answers queue in `answers_` and are written one at a
// time, in order. The next read starts only while fewer than `window_`
// frames are between "read" and "written" (the per-stream backpressure), and
// never before the frame read last is handled: frames are submitted in the
// order read, and a half-close read meanwhile cannot end the stream OK
// before HandleFrame has had its say (a closed session).
//
// The stream finishes through ReactorLifetime once every frame it read is
// answered (or the client can no longer hear the answers). With a maximum
// stream duration an alarm holds a pin from the start until it fires
// (DEADLINE_EXCEEDED) or is cancelled because the stream ends for another
// reason; either way its callback drops the pin.
class TrackReactor final
    : public ReactorLifetime<grpc::ServerBidiReactor<vo::v1::Frame, vo::v1::PoseUpdate>> {
 public:
  // `principal` is the caller's, or why it is refused (the stream then
  // finishes with that status before reading anything).
  TrackReactor(VoService* service, grpc::CallbackServerContext* context,
               const absl::StatusOr<std::string>& principal);

  void OnReadDone(bool ok) override;
  void OnWriteDone(bool ok) override;
  void OnCancel() override;
  void OnDone() override;

 private:
  struct Actions {
    bool read = false;
    bool write = false;
  };

  // Decides what to start next and takes a pin that Act() releases.
  Actions NextActionsLocked();
  void Act(const Actions& a);
  void ArmAlarm(absl::Duration max_duration);
  void OnAlarm(bool fired, absl::Duration max_duration);
  // Ends the stream after the frames already read are answered.
  void FailStream(absl::Status status);
  // The session the frame belongs to, binding the stream on its first
  // frame; null after FailStream.
  std::shared_ptr<Session> SessionFor(const vo::v1::Frame& frame);
  // With a pin held and without the lock; one at a time (no read starts
  // while handling_frame_), so last_index_ needs no lock.
  void HandleFrame(vo::v1::Frame frame);
  // From the session, on a worker thread, once per submitted frame, in order.
  void OnFrameDone(FrameAnswer answer);

  bool IdleLocked() const override;
  bool ReleaseHolds() override;
  void StopOutsidePins() override;
  absl::Status DrainStatus() const override;
  std::string FinishLogLineLocked(const absl::Status& status) const override;

  VoService* const service_;
  grpc::CallbackServerContext* const context_;  // gRPC's; valid until OnDone
  const int window_;
  std::optional<uint64_t> last_index_;  // of this stream; see HandleFrame
  grpc::Alarm alarm_;                   // --max_stream_duration_s, when set

  // Guarded by mu_.
  vo::v1::Frame request_;             // gRPC's between StartRead and OnReadDone
  vo::v1::PoseUpdate response_;       // gRPC's between StartWrite and OnWriteDone
  std::shared_ptr<Session> session_;  // bound by the first frame
  std::deque<vo::v1::PoseUpdate> answers_;
  int frames_outstanding_ = 0;  // submitted, not answered yet
  int64_t frames_read_ = 0;
  int64_t answers_written_ = 0;
  bool read_in_flight_ = false;
  bool handling_frame_ = false;  // between OnReadDone(true) and HandleFrame's return
  bool write_in_flight_ = false;
  bool reads_done_ = false;
  bool cancelled_ = false;
  bool write_failed_ = false;
  bool alarm_armed_ = false;      // holds a pin until its callback runs
  bool alarm_set_ = false;        // Set() has returned
  bool alarm_cancelled_ = false;  // Cancel() requested once
};

}  // namespace vo::server

#endif  // VO_SERVER_SRC_TRACK_REACTOR_H_
