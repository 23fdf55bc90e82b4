#include "foxglove_server.h"

#include <glog/logging.h>
#include <pthread.h>

#include <asio.hpp>
#include <functional>
#include <map>
#include <mutex>
#include <set>
#include <thread>
#include <utility>
#include <vector>
#include <websocketpp/config/asio_no_tls.hpp>
#include <websocketpp/server.hpp>

#include "absl/strings/str_cat.h"
#include "foxglove_handshake.h"
#include "foxglove_messages.h"
#include "foxglove_session_feed.h"
#include "metrics.h"
#include "session_registry.h"

namespace vo::server {
namespace {

using WsServer = websocketpp::server<websocketpp::config::asio>;
using Hdl = websocketpp::connection_hdl;
using Opcode = websocketpp::frame::opcode::value;

// /tf is one channel for all sessions; session channels start after it.
constexpr uint32_t kTfChannel = 1;
// Client text messages are a few hundred bytes; this bounds what a hostile
// client can make the server buffer for one message.
constexpr size_t kMaxClientMessageBytes = 64 << 10;

// A connected viewer. Touched only on the event-loop thread.
struct Viewer {
  std::string principal;
  std::map<uint32_t, uint32_t> channel_by_subscription;
  std::map<uint32_t, uint32_t> subscription_by_channel;
  struct Cursor {
    uint64_t next_index = 0;  // the next frame index to send
    bool lagging = false;     // its socket filled: resume at the newest pose
    size_t path_size_sent = 0;
    absl::Time path_sent = absl::InfinitePast();
  };
  // By subscription, then session: each subscription replays a session from
  // its first pose, whenever it was made.
  std::map<uint32_t, std::map<std::string, Cursor>> cursors;

  const uint32_t* Subscription(uint32_t channel) const {
    auto it = subscription_by_channel.find(channel);
    return it == subscription_by_channel.end() ? nullptr : &it->second;
  }
};

}  // namespace

struct FoxgloveServer::Impl {
  FoxgloveServerOptions options;
  SessionRegistry* registry = nullptr;
  asio::io_context io;
  WsServer ws;
  asio::steady_timer timer{io};
  std::thread thread;
  std::once_flag stop_once;

  // Event-loop thread only.
  uint32_t next_channel_id = kTfChannel + 1;
  std::map<std::string, std::unique_ptr<FoxgloveSessionFeed>> feeds;  // by session id
  std::map<Hdl, Viewer, std::owner_less<Hdl>> viewers;
  std::map<Hdl, std::string, std::owner_less<Hdl>> accepted;  // principal, until open
  bool stopping = false;

  bool Visible(const Viewer& viewer, const FoxgloveSessionFeed& feed) const {
    return options.tokens == nullptr || viewer.principal == feed.principal();
  }

  void Send(Hdl hdl, const std::string& payload, Opcode opcode) {
    std::error_code ec;
    ws.send(hdl, payload, opcode, ec);  // a failed send: the close handler follows
  }

  bool Validate(Hdl hdl);
  void OnOpen(Hdl hdl);
  void OnClose(Hdl hdl);
  void OnMessage(Hdl hdl, WsServer::message_ptr message);
  void Subscribe(Hdl hdl, Viewer& viewer, const FoxgloveClientOp& op);
  void Unsubscribe(Viewer& viewer, const FoxgloveClientOp& op);
  void SyncSessions();
  void AddFeed(const std::shared_ptr<Session>& session);
  void RemoveFeed(const std::string& id);
  void Pump(Hdl hdl, Viewer& viewer, FoxgloveSessionFeed& feed);
  // Sends the subscription's poses from its cursor on; false once the
  // socket holds max_queued_bytes.
  bool PumpChannel(WsServer::connection_type& con, Hdl hdl, uint32_t subscription, uint32_t channel,
                   const FoxgloveSessionFeed& feed, Viewer::Cursor& cursor);
  void SendPath(Hdl hdl, uint32_t subscription, const FoxgloveSessionFeed& feed,
                Viewer::Cursor& cursor);
  void PumpAll(const FoxgloveSessionFeed* only);
  void OnTick();
  void ArmTimer();
  void StopOnLoop();
};

bool FoxgloveServer::Impl::Validate(Hdl hdl) {
  WsServer::connection_ptr con = ws.get_con_from_hdl(hdl);
  if (stopping) {
    con->set_status(websocketpp::http::status_code::service_unavailable);
    return false;
  }
  if (!OffersFoxgloveSubprotocol(con->get_requested_subprotocols())) {
    con->set_status(websocketpp::http::status_code::bad_request,
                    "expected subprotocol " + std::string(kFoxgloveSubprotocol));
    return false;
  }
  std::string principal(kAnonymousPrincipal);
  if (options.tokens != nullptr) {
    absl::StatusOr<std::string> who = options.tokens->Authenticate(
        FoxgloveAuthorization(con->get_request_header("Authorization"), con->get_resource()));
    if (!who.ok()) {
      con->set_status(websocketpp::http::status_code::unauthorized);
      return false;
    }
    principal = *std::move(who);
  }
  if (static_cast<int>(viewers.size() + accepted.size()) >= options.max_clients) {
    con->set_status(websocketpp::http::status_code::service_unavailable,
                    absl::StrCat("at most ", options.max_clients, " Foxglove clients"));
    return false;
  }
  std::error_code ec;
  con->select_subprotocol(std::string(kFoxgloveSubprotocol), ec);
  if (ec) return false;
  accepted[hdl] = std::move(principal);
  return true;
}

void FoxgloveServer::Impl::OnOpen(Hdl hdl) {
  Viewer& viewer = viewers[hdl];
  viewer.principal = accepted[hdl];
  accepted.erase(hdl);
  Send(hdl, FoxgloveServerInfo("vo_server", ""), Opcode::text);
  std::vector<FoxgloveChannel> channels = {
      {kTfChannel, "/tf", "foxglove.FrameTransform", FrameTransformSchema()}};
  for (const auto& [id, feed] : feeds) {
    if (!Visible(viewer, *feed)) continue;
    for (FoxgloveChannel& c : feed->Channels()) channels.push_back(std::move(c));
  }
  Send(hdl, FoxgloveAdvertise(channels), Opcode::text);
}

void FoxgloveServer::Impl::OnClose(Hdl hdl) {
  viewers.erase(hdl);
  accepted.erase(hdl);
}

void FoxgloveServer::Impl::OnMessage(Hdl hdl, WsServer::message_ptr message) {
  auto it = viewers.find(hdl);
  if (it == viewers.end()) return;
  if (message->get_opcode() != Opcode::text) {
    Send(hdl, FoxgloveStatus(2, "this server takes no client messages (no clientPublish)"),
         Opcode::text);
    return;
  }
  absl::StatusOr<FoxgloveClientOp> op = ParseFoxgloveClientOp(message->get_payload());
  if (!op.ok()) {
    Send(hdl, FoxgloveStatus(2, op.status().message()), Opcode::text);
    return;
  }
  switch (op->kind) {
    case FoxgloveClientOp::Kind::kSubscribe:
      Subscribe(hdl, it->second, *op);
      break;
    case FoxgloveClientOp::Kind::kUnsubscribe:
      Unsubscribe(it->second, *op);
      break;
    case FoxgloveClientOp::Kind::kOther:
      Send(hdl, FoxgloveStatus(1, absl::StrCat("unsupported op '", op->op, "'")), Opcode::text);
      break;
  }
}

void FoxgloveServer::Impl::Subscribe(Hdl hdl, Viewer& viewer, const FoxgloveClientOp& op) {
  std::set<FoxgloveSessionFeed*> touched;
  for (const FoxgloveClientOp::Subscription& s : op.subscriptions) {
    FoxgloveSessionFeed* owner = nullptr;
    for (const auto& [id, feed] : feeds) {
      if (s.channel_id >= feed->pose_channel() && s.channel_id <= feed->stats_channel()) {
        owner = feed.get();
      }
    }
    const bool known = s.channel_id == kTfChannel || (owner != nullptr && Visible(viewer, *owner));
    if (!known || viewer.channel_by_subscription.count(s.id) > 0 ||
        viewer.subscription_by_channel.count(s.channel_id) > 0) {
      Send(hdl,
           FoxgloveStatus(1, absl::StrCat("cannot subscribe ", s.id, " to channel ", s.channel_id)),
           Opcode::text);
      continue;
    }
    viewer.channel_by_subscription[s.id] = s.channel_id;
    viewer.subscription_by_channel[s.channel_id] = s.id;
    if (owner != nullptr) touched.insert(owner);
  }
  if (std::any_of(op.subscriptions.begin(), op.subscriptions.end(),
                  [](const auto& s) { return s.channel_id == kTfChannel; })) {
    for (const auto& [id, feed] : feeds) touched.insert(feed.get());
  }
  for (FoxgloveSessionFeed* feed : touched) {
    if (Visible(viewer, *feed)) Pump(hdl, viewer, *feed);
  }
}

void FoxgloveServer::Impl::Unsubscribe(Viewer& viewer, const FoxgloveClientOp& op) {
  for (uint32_t id : op.subscription_ids) {
    auto it = viewer.channel_by_subscription.find(id);
    if (it == viewer.channel_by_subscription.end()) continue;
    viewer.subscription_by_channel.erase(it->second);
    viewer.channel_by_subscription.erase(it);
    viewer.cursors.erase(id);
  }
}

void FoxgloveServer::Impl::SyncSessions() {
  std::set<std::string> live;
  for (const std::shared_ptr<Session>& session : registry->List()) {
    if (session->closed()) continue;
    live.insert(session->id());
    if (feeds.count(session->id()) == 0) AddFeed(session);
  }
  std::vector<std::string> gone;
  for (const auto& [id, feed] : feeds) {
    if (live.count(id) == 0) gone.push_back(id);
  }
  for (const std::string& id : gone) RemoveFeed(id);
}

void FoxgloveServer::Impl::AddFeed(const std::shared_ptr<Session>& session) {
  const std::string id = session->id();
  auto feed = std::make_unique<FoxgloveSessionFeed>(session, next_channel_id, [this, id] {
    asio::post(io, [this, id] {
      auto it = feeds.find(id);
      if (it == feeds.end()) return;
      it->second->ClearWake();
      PumpAll(it->second.get());
    });
  });
  next_channel_id += 3;
  const std::string advertise = FoxgloveAdvertise(feed->Channels());
  for (auto& [hdl, viewer] : viewers) {
    if (Visible(viewer, *feed)) Send(hdl, advertise, Opcode::text);
  }
  feeds[id] = std::move(feed);
}

void FoxgloveServer::Impl::RemoveFeed(const std::string& id) {
  FoxgloveSessionFeed& feed = *feeds[id];
  // The last poses of a closed session still go out before its channels go.
  PumpAll(&feed);
  const std::vector<uint32_t> channels = {feed.pose_channel(), feed.path_channel(),
                                          feed.stats_channel()};
  const std::string unadvertise = FoxgloveUnadvertise(channels);
  for (auto& [hdl, viewer] : viewers) {
    if (!Visible(viewer, feed)) continue;
    for (uint32_t channel : channels) {
      if (const uint32_t* sub = viewer.Subscription(channel)) {
        const uint32_t subscription = *sub;
        viewer.cursors.erase(subscription);
        viewer.channel_by_subscription.erase(subscription);
        viewer.subscription_by_channel.erase(channel);
      }
    }
    for (auto& [sub, by_session] : viewer.cursors) by_session.erase(id);
    Send(hdl, unadvertise, Opcode::text);
  }
  feeds.erase(id);
}

void FoxgloveServer::Impl::Pump(Hdl hdl, Viewer& viewer, FoxgloveSessionFeed& feed) {
  std::error_code ec;
  WsServer::connection_ptr con = ws.get_con_from_hdl(hdl, ec);
  if (ec) return;
  for (uint32_t channel : {feed.pose_channel(), kTfChannel, feed.stats_channel()}) {
    const uint32_t* sub = viewer.Subscription(channel);
    if (sub == nullptr) continue;
    Viewer::Cursor& cursor = viewer.cursors[*sub][feed.session()->id()];
    if (!PumpChannel(*con, hdl, *sub, channel, feed, cursor)) return;  // the socket is full
  }
  if (const uint32_t* sub = viewer.Subscription(feed.path_channel())) {
    if (con->get_buffered_amount() <= options.max_queued_bytes) {
      SendPath(hdl, *sub, feed, viewer.cursors[*sub][feed.session()->id()]);
    }
  }
}

bool FoxgloveServer::Impl::PumpChannel(WsServer::connection_type& con, Hdl hdl,
                                       uint32_t subscription, uint32_t channel,
                                       const FoxgloveSessionFeed& feed, Viewer::Cursor& cursor) {
  const TrajectoryStore& trajectory = feed.session()->trajectory();
  while (true) {
    if (con.get_buffered_amount() > options.max_queued_bytes) {
      cursor.lagging = true;
      return false;
    }
    if (cursor.lagging) {
      // Fell behind: the poses it missed are in /path; go on from the newest.
      cursor.lagging = false;
      if (std::optional<uint64_t> last = feed.session()->last_processed_index()) {
        cursor.next_index = std::max(cursor.next_index, *last);
      }
    }
    std::optional<TrajectoryEntry> entry = trajectory.FirstAtOrAfter(cursor.next_index);
    if (!entry.has_value()) return true;
    cursor.next_index = entry->frame_index + 1;
    const uint64_t log_time_ns =
        static_cast<uint64_t>(std::max<int64_t>(0, entry->result.timestamp_ns));
    const std::string payload = channel == kTfChannel
                                    ? FoxgloveFrameTransform(*entry, feed.camera_frame())
                                : channel == feed.pose_channel() ? FoxglovePoseInFrame(*entry)
                                                                 : FoxgloveTrackStats(*entry);
    Send(hdl, FoxgloveMessageData(subscription, log_time_ns, payload), Opcode::binary);
  }
}

void FoxgloveServer::Impl::SendPath(Hdl hdl, uint32_t subscription, const FoxgloveSessionFeed& feed,
                                    Viewer::Cursor& cursor) {
  const absl::Time now = absl::Now();
  const TrajectoryStore& trajectory = feed.session()->trajectory();
  if (trajectory.size() == cursor.path_size_sent ||
      now - cursor.path_sent < options.path_interval) {
    return;  // nothing new, or too soon: the next wake or tick retries
  }
  const std::vector<TrajectoryEntry> poses = trajectory.Snapshot();
  cursor.path_size_sent = poses.size();
  cursor.path_sent = now;
  const uint64_t log_time_ns =
      poses.empty() ? 0
                    : static_cast<uint64_t>(std::max<int64_t>(0, poses.back().result.timestamp_ns));
  Send(hdl, FoxgloveMessageData(subscription, log_time_ns, FoxglovePosesInFrame(poses)),
       Opcode::binary);
}

void FoxgloveServer::Impl::PumpAll(const FoxgloveSessionFeed* only) {
  for (auto& [hdl, viewer] : viewers) {
    for (auto& [id, feed] : feeds) {
      if ((only == nullptr || feed.get() == only) && Visible(viewer, *feed)) {
        Pump(hdl, viewer, *feed);
      }
    }
  }
}

void FoxgloveServer::Impl::OnTick() {
  if (stopping) return;
  SyncSessions();
  PumpAll(nullptr);
  ArmTimer();
}

void FoxgloveServer::Impl::ArmTimer() {
  timer.expires_after(absl::ToChronoMilliseconds(options.poll_interval));
  timer.async_wait([this](const std::error_code& ec) {
    if (!ec) OnTick();
  });
}

void FoxgloveServer::Impl::StopOnLoop() {
  stopping = true;
  timer.cancel();
  std::error_code ec;
  ws.stop_listening(ec);
  for (auto& [hdl, viewer] : viewers) {
    ws.close(hdl, websocketpp::close::status::going_away, "server is shutting down", ec);
  }
  feeds.clear();  // unregisters every watcher before the loop ends
  if (viewers.empty()) {
    io.stop();
    return;
  }
  // Closing handshakes get a moment; then the loop ends regardless.
  timer.expires_after(std::chrono::milliseconds(500));
  timer.async_wait([this](const std::error_code&) { io.stop(); });
}

absl::StatusOr<std::unique_ptr<FoxgloveServer>> FoxgloveServer::Start(FoxgloveServerOptions options,
                                                                      SessionRegistry* registry) {
  std::string host;
  int port = 0;
  if (absl::Status s = SplitHostPort(options.listen, &host, &port); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("foxglove_listen: ", s.message()));
  }
  auto impl = std::make_unique<Impl>();
  impl->options = std::move(options);
  impl->registry = registry;
  Impl* p = impl.get();
  WsServer& ws = impl->ws;
  ws.clear_access_channels(websocketpp::log::alevel::all);
  ws.clear_error_channels(websocketpp::log::elevel::all);
  std::error_code ec;
  ws.init_asio(&impl->io, ec);
  ws.set_reuse_addr(true);
  ws.set_max_message_size(kMaxClientMessageBytes);
  ws.set_validate_handler([p](Hdl hdl) { return p->Validate(hdl); });
  ws.set_open_handler([p](Hdl hdl) { p->OnOpen(hdl); });
  ws.set_close_handler([p](Hdl hdl) { p->OnClose(hdl); });
  ws.set_fail_handler([p](Hdl hdl) { p->OnClose(hdl); });
  ws.set_message_handler([p](Hdl hdl, WsServer::message_ptr m) { p->OnMessage(hdl, m); });
  if (!ec) ws.listen(host.empty() ? "0.0.0.0" : host, std::to_string(port), ec);
  if (!ec) ws.start_accept(ec);
  if (ec) {
    return absl::UnavailableError(
        absl::StrCat("cannot listen on ", impl->options.listen, ": ", ec.message()));
  }
  const int bound = ws.get_local_endpoint(ec).port();
  p->SyncSessions();
  p->ArmTimer();
  impl->thread = std::thread([p] {
    // Named, so top -H and the benchmark can tell the viewers' CPU apart.
    pthread_setname_np(pthread_self(), "vo-foxglove");
    p->io.run();
  });
  return std::unique_ptr<FoxgloveServer>(new FoxgloveServer(std::move(impl), bound));
}

FoxgloveServer::FoxgloveServer(std::unique_ptr<Impl> impl, int port)
    : impl_(std::move(impl)), port_(port) {}

FoxgloveServer::~FoxgloveServer() { Stop(); }

void FoxgloveServer::Stop() {
  std::call_once(impl_->stop_once, [this] {
    asio::post(impl_->io, [this] { impl_->StopOnLoop(); });
    if (impl_->thread.joinable()) impl_->thread.join();
  });
}

}  // namespace vo::server
