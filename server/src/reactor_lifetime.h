#ifndef VO_SERVER_SRC_REACTOR_LIFETIME_H_
#define VO_SERVER_SRC_REACTOR_LIFETIME_H_

#include <glog/logging.h>

#include <mutex>
#include <optional>
#include <string>
#include <utility>

#include "absl/status/status.h"
#include "status_conversion.h"
#include "vo_service.h"

namespace vo::server {

// The lifetime protocol every server streaming reactor follows, so Track and
// WatchSession cannot drift apart on the part that is easy to get wrong:
//
// - Every way out (client done, cancel, drain, failed write, an error) sets
//   the final status once (EndLocked); the first one wins.
// - A pin is held by any code that works on the reactor without its lock
//   (an operation being started, a drain, a session notification, queued
//   work), so the reactor cannot finish and be deleted under it.
// - MaybeFinish calls Finish exactly once: when the final status is set,
//   nobody holds a pin and the reactor reports nothing in flight
//   (IdleLocked). gRPC requires Finish even after a cancel. `delete this`
//   stays in the reactor's OnDone.
//
// `mu_` guards the reactor's state; it is released before any Start* or
// Finish call. GrpcReactor is grpc::ServerBidiReactor<...> or
// grpc::ServerWriteReactor<...>.
template <typename GrpcReactor>
class ReactorLifetime : public GrpcReactor, public DrainableStream {
 public:
  void PinForDrain() final {
    std::lock_guard<std::mutex> lock(mu_);
    ++pins_;
  }

  void DrainAndUnpin() final {
    {
      std::lock_guard<std::mutex> lock(mu_);
      EndLocked(DrainStatus());
      --pins_;
    }
    MaybeFinish();
  }

 protected:
  ReactorLifetime() = default;
  ~ReactorLifetime() = default;

  void PinLocked() { ++pins_; }
  void UnpinLocked() { --pins_; }
  // Sets the final status unless one is set already.
  void EndLocked(absl::Status status) {
    if (!final_status_.has_value()) final_status_ = std::move(status);
  }
  bool ending_locked() const { return final_status_.has_value(); }
  bool finished_locked() const { return finish_called_; }

  // Drops a pin taken under the lock, then finishes if that was the last
  // thing keeping the reactor.
  void Unpin() {
    {
      std::lock_guard<std::mutex> lock(mu_);
      --pins_;
    }
    MaybeFinish();
  }

  void MaybeFinish() {
    if (!ReleaseHolds()) return;
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (!CanFinishLocked()) return;
    }
    StopOutsidePins();
    // Decided again: a pin may have been taken before StopOutsidePins.
    grpc::Status status;
    std::string log_line;
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (!CanFinishLocked()) return;
      finish_called_ = true;
      status = ToGrpcStatus(*final_status_);
      log_line = FinishLogLineLocked(*final_status_);
    }
    if (!log_line.empty()) LOG(INFO) << log_line;
    this->Finish(status);
  }

  // Nothing of the reactor's own in flight (reads, writes, queued frames).
  virtual bool IdleLocked() const = 0;
  // Called without the lock each time the reactor might finish. False when
  // it started something whose callback calls MaybeFinish again (and so
  // this attempt ends here).
  virtual bool ReleaseHolds() { return true; }
  // Without the lock; idempotent. After it returns neither the service nor
  // a session can pin the reactor.
  virtual void StopOutsidePins() = 0;
  // The status a drain ends the stream with.
  virtual absl::Status DrainStatus() const = 0;
  // A line to log when the stream finishes (empty: none).
  virtual std::string FinishLogLineLocked(const absl::Status& /*status*/) const { return ""; }

  std::mutex mu_;

 private:
  bool CanFinishLocked() const {
    return final_status_.has_value() && !finish_called_ && pins_ == 0 && IdleLocked();
  }

  std::optional<absl::Status> final_status_;
  int pins_ = 0;
  bool finish_called_ = false;
};

}  // namespace vo::server

#endif  // VO_SERVER_SRC_REACTOR_LIFETIME_H_
