#ifndef VO_SERVER_SRC_FOXGLOVE_SESSION_FEED_H_
#define VO_SERVER_SRC_FOXGLOVE_SESSION_FEED_H_

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "foxglove_messages.h"
#include "session.h"

namespace vo::server {

// One session as the Foxglove endpoint shows it: its three channels and a
// watcher on the session, registered like a WatchSession stream's.
//
// The session notifies on a worker thread after every pose. The feed only
// calls `wake` (which posts to the endpoint's event loop) and at most once
// until ClearWake(): tracking never waits for a viewer and the event loop
// never queues more than one wake per session, however slow it is. Viewers
// read the poses from the session's trajectory with their own cursors.
class FoxgloveSessionFeed final : public SessionWatcher {
 public:
  // Channels get ids first_channel_id .. first_channel_id + 2. `wake` runs
  // on a worker thread and must not block.
  FoxgloveSessionFeed(std::shared_ptr<Session> session, uint32_t first_channel_id,
                      std::function<void()> wake);
  // Unregisters and waits for a notification in progress to finish.
  ~FoxgloveSessionFeed();

  FoxgloveSessionFeed(const FoxgloveSessionFeed&) = delete;
  FoxgloveSessionFeed& operator=(const FoxgloveSessionFeed&) = delete;

  const std::shared_ptr<Session>& session() const { return session_; }
  const std::string& principal() const { return session_->config().principal; }
  uint32_t pose_channel() const { return first_channel_id_; }
  uint32_t path_channel() const { return first_channel_id_ + 1; }
  uint32_t stats_channel() const { return first_channel_id_ + 2; }
  // The session's camera in /tf, child of `world`.
  const std::string& camera_frame() const { return camera_frame_; }
  std::vector<FoxgloveChannel> Channels() const;

  // Called by the event loop when it handles a wake: the next pose wakes it again.
  void ClearWake() { wake_posted_.store(false); }

  void PinForNotify() override;
  void NotifyAndUnpin() override;

 private:
  const std::shared_ptr<Session> session_;
  const uint32_t first_channel_id_;
  const std::function<void()> wake_;
  // Topics carry the short id: the whole id is the session's access token,
  // and a viewer (without auth, anyone who can connect) must not learn it.
  const std::string short_id_;
  const std::string camera_frame_;
  std::atomic<bool> wake_posted_{false};

  std::mutex mu_;
  std::condition_variable unpinned_;
  int pins_ = 0;  // guarded by mu_
};

}  // namespace vo::server

#endif  // VO_SERVER_SRC_FOXGLOVE_SESSION_FEED_H_
