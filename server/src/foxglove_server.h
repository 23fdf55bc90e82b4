#ifndef VO_SERVER_SRC_FOXGLOVE_SERVER_H_
#define VO_SERVER_SRC_FOXGLOVE_SERVER_H_

#include <cstddef>
#include <memory>
#include <string>

#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "auth.h"

namespace vo::server {

class SessionRegistry;

struct FoxgloveServerOptions {
  std::string listen;  // HOST:PORT; port 0 picks a free one
  // Viewers connected at once; more are refused at the upgrade (HTTP 503),
  // since every viewer costs a JSON encoding of every pose it follows.
  int max_clients = 8;
  // With a table, the upgrade needs a token and a viewer sees only its
  // principal's sessions; null = no auth, every session is shown.
  std::shared_ptr<const TokenTable> tokens;
  // Bytes a viewer's socket may have queued before the server stops sending
  // it poses; once it drains, the viewer resumes at the newest pose. This is
  // the whole per-viewer buffer: a stalled viewer costs at most this much.
  size_t max_queued_bytes = size_t{1} << 20;
  // How often the registry is polled for new and closed sessions, and
  // queued work (paths, viewers that drained) is retried.
  absl::Duration poll_interval = absl::Milliseconds(500);
  // The path (whole trajectory) goes out at most this often per viewer.
  absl::Duration path_interval = absl::Milliseconds(500);
};

// vo_server --foxglove_listen: the Foxglove WebSocket protocol v1
// (websocketpp over standalone Asio) on its own thread. Per session it
// advertises /vo/<short id>/pose, /path and /stats, plus one /tf channel
// with every visible session's camera, and follows sessions created and
// closed later. It reads sessions through the registry and their watcher
// API only, so it never slows tracking.
//
// `registry` must outlive the server. Thread-safe: Stop() from any thread.
class FoxgloveServer {
 public:
  // InvalidArgument for a bad address, Unavailable when it cannot bind.
  static absl::StatusOr<std::unique_ptr<FoxgloveServer>> Start(FoxgloveServerOptions options,
                                                               SessionRegistry* registry);
  ~FoxgloveServer();  // Stop()

  // Closes every viewer (going away) and joins the thread. Idempotent.
  void Stop();
  int port() const { return port_; }

  struct Impl;

 private:
  explicit FoxgloveServer(std::unique_ptr<Impl> impl, int port);
  std::unique_ptr<Impl> impl_;
  int port_;
};

}  // namespace vo::server

#endif  // VO_SERVER_SRC_FOXGLOVE_SERVER_H_
