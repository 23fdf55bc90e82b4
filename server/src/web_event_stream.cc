#include "web_event_stream.h"

#include <google/protobuf/util/json_util.h>

#include <optional>
#include <utility>

#include "absl/strings/str_cat.h"
#include "proto_conversion.h"

namespace vo::server {

WebEventStream::WebEventStream(std::shared_ptr<Session> session, uint64_t from_frame)
    : session_(std::move(session)), next_index_(from_frame) {}

WebEventStream::~WebEventStream() { Detach(); }

void WebEventStream::Attach() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (attached_) return;
    attached_ = true;
  }
  session_->AddWatcher(this);
}

void WebEventStream::Detach() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (!attached_) return;
    attached_ = false;
  }
  session_->RemoveWatcher(this);
  // A notification pinned before RemoveWatcher may still be running.
  std::unique_lock<std::mutex> lock(mu_);
  cv_.wait(lock, [this] { return pins_ == 0; });
}

void WebEventStream::PinForNotify() {
  std::lock_guard<std::mutex> lock(mu_);
  ++pins_;
}

void WebEventStream::NotifyAndUnpin() {
  std::lock_guard<std::mutex> lock(mu_);
  ++notifications_;
  --pins_;
  cv_.notify_all();
}

bool WebEventStream::NextEvents(int max_events, absl::Duration wait, std::string* out) {
  uint64_t seen = 0;
  {
    std::lock_guard<std::mutex> lock(mu_);
    seen = notifications_;
  }
  std::optional<TrajectoryEntry> entry = session_->trajectory().FirstAtOrAfter(next_index_);
  if (!entry.has_value()) {
    // Closed is read before the last look at the trajectory, so the final
    // poses of a closing session are never missed.
    const bool closed = session_->closed();
    entry = session_->trajectory().FirstAtOrAfter(next_index_);
    if (!entry.has_value() && closed) return false;
  }
  if (!entry.has_value()) {
    std::unique_lock<std::mutex> lock(mu_);
    cv_.wait_for(lock, absl::ToChronoMilliseconds(wait), [&] { return notifications_ != seen; });
    lock.unlock();
    entry = session_->trajectory().FirstAtOrAfter(next_index_);
  }
  google::protobuf::util::JsonPrintOptions json_options;
  json_options.always_print_primitive_fields = true;
  for (int i = 0; i < max_events && entry.has_value(); ++i) {
    std::string json;
    (void)google::protobuf::util::MessageToJsonString(PoseUpdateFromEntry(*entry, false), &json,
                                                      json_options);
    absl::StrAppend(out, "id: ", entry->frame_index, "\ndata: ", json, "\n\n");
    next_index_ = entry->frame_index + 1;
    if (i + 1 < max_events) entry = session_->trajectory().FirstAtOrAfter(next_index_);
  }
  return true;
}

}  // namespace vo::server
