#ifndef VO_SERVER_SRC_WEB_EVENT_STREAM_H_
#define VO_SERVER_SRC_WEB_EVENT_STREAM_H_

#include <condition_variable>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>

#include "absl/time/time.h"
#include "session.h"

namespace vo::server {

// One browser's Server-Sent Events view of a session: what WatchSession
// gives, as `PoseUpdate` JSON events. Like the Watch reactor it keeps only a
// cursor into the session's trajectory, so a viewer that stops reading
// holds no poses of its own: it falls behind and, when it reads again (or
// reconnects with Last-Event-ID), is resynchronised from the stored
// trajectory. Tracking only ever signals a condition variable here.
//
// Thread-safe. Attach() subscribes; Detach() (or the destructor) must run
// before the session may forget the watcher.
class WebEventStream final : public SessionWatcher {
 public:
  WebEventStream(std::shared_ptr<Session> session, uint64_t from_frame);
  ~WebEventStream();

  void Attach();
  // Unsubscribes and waits out a notification in progress. Idempotent.
  void Detach();

  // Appends up to `max_events` events ("id: N\ndata: {...}\n\n") from the
  // cursor on to `out`, waiting up to `wait` for the first. False once the
  // session is closed and every pose was sent (the stream should end).
  bool NextEvents(int max_events, absl::Duration wait, std::string* out);

  void PinForNotify() override;
  void NotifyAndUnpin() override;

 private:
  const std::shared_ptr<Session> session_;
  uint64_t next_index_;  // only the serving thread touches it

  std::mutex mu_;
  std::condition_variable cv_;
  uint64_t notifications_ = 0;
  int pins_ = 0;
  bool attached_ = false;
};

}  // namespace vo::server

#endif  // VO_SERVER_SRC_WEB_EVENT_STREAM_H_
