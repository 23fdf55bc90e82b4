#include "foxglove_session_feed.h"

#include <utility>

#include "absl/strings/str_cat.h"
#include "types.h"

namespace vo::server {

FoxgloveSessionFeed::FoxgloveSessionFeed(std::shared_ptr<Session> session,
                                         uint32_t first_channel_id, std::function<void()> wake)
    : session_(std::move(session)),
      first_channel_id_(first_channel_id),
      wake_(std::move(wake)),
      short_id_(ShortSessionId(session_->id())),
      camera_frame_(absl::StrCat("vo/", short_id_, "/camera")) {
  session_->AddWatcher(this);
}

FoxgloveSessionFeed::~FoxgloveSessionFeed() {
  session_->RemoveWatcher(this);
  // The session may have pinned us just before the removal.
  std::unique_lock<std::mutex> lock(mu_);
  unpinned_.wait(lock, [this] { return pins_ == 0; });
}

std::vector<FoxgloveChannel> FoxgloveSessionFeed::Channels() const {
  const std::string prefix = absl::StrCat("/vo/", short_id_, "/");
  return {
      {pose_channel(), prefix + "pose", "foxglove.PoseInFrame", PoseInFrameSchema()},
      {path_channel(), prefix + "path", "foxglove.PosesInFrame", PosesInFrameSchema()},
      {stats_channel(), prefix + "stats", "vo.TrackStats", TrackStatsSchema()},
  };
}

void FoxgloveSessionFeed::PinForNotify() {
  std::lock_guard<std::mutex> lock(mu_);
  ++pins_;
}

void FoxgloveSessionFeed::NotifyAndUnpin() {
  if (!wake_posted_.exchange(true)) wake_();
  std::lock_guard<std::mutex> lock(mu_);
  if (--pins_ == 0) unpinned_.notify_all();
}

}  // namespace vo::server
