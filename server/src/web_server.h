#ifndef VO_SERVER_SRC_WEB_SERVER_H_
#define VO_SERVER_SRC_WEB_SERVER_H_

#include <memory>
#include <string>

#include "absl/status/statusor.h"
#include "metrics.h"
#include "vo_service.h"

namespace vo::server {

struct WebServerOptions {
  std::string listen;  // HOST:PORT; port 0 picks a free one
  // Both set: HTTPS with this certificate (the gRPC port's).
  std::string tls_cert_file;
  std::string tls_key_file;
  // Open event streams (live viewers) at once; more get 503.
  int max_viewers = 16;
};

// The web view (--http_listen): the pages of server/web/, the JSON API in the
// protobuf JSON mapping of vo.v1 (ListSessionsResponse,
// GetTrajectoryResponse, Server-Sent Events of PoseUpdate), and /metrics.
// Callers and sessions are checked by the service's own helpers
// (AuthenticateHeaders, FindOwned), so HTTP sees exactly what gRPC would.
//
// Runs on cpp-httplib's own threads; an event stream holds one of them and
// never blocks tracking (web_event_stream.h). Does not own `service` or
// `metrics`, which must outlive it.
class WebServer {
 public:
  // InvalidArgument for a bad address or TLS files, Unavailable when it
  // cannot bind.
  static absl::StatusOr<std::unique_ptr<WebServer>> Start(const WebServerOptions& options,
                                                          const VoService* service,
                                                          const Metrics* metrics);
  ~WebServer();  // ends open event streams, stops and joins

  int port() const;
  int num_viewers() const;

 private:
  struct Impl;
  explicit WebServer(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace vo::server

#endif  // VO_SERVER_SRC_WEB_SERVER_H_
