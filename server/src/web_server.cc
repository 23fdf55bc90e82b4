#include "web_server.h"

#include <glog/logging.h>
#include <google/protobuf/struct.pb.h>
#include <google/protobuf/util/json_util.h>
#include <httplib.h>

#include <atomic>
#include <chrono>
#include <cstdint>
#include <thread>
#include <utility>
#include <vector>

#include "absl/strings/ascii.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "web_assets.h"
#include "web_event_stream.h"

namespace vo::server {
namespace {

namespace v1 = ::vo::v1;

// A browser sends a few hundred bytes; these leave room for long tokens and
// proxies' headers while refusing anything that only costs memory.
constexpr size_t kMaxUrlBytes = 2048;
constexpr size_t kMaxHeaderBytes = 8192;
// Events written per wake-up: bounds the server's buffer for one viewer
// that resynchronises thousands of frames at once.
constexpr int kMaxEventsPerWrite = 64;
// How often an idle event stream sends a comment: notices a closed
// connection and lets shutdown end the stream.
constexpr absl::Duration kEventPollInterval = absl::Seconds(1);
constexpr char kTokenCookie[] = "vo_token";

int HttpStatusOf(absl::StatusCode code) {
  switch (code) {
    case absl::StatusCode::kOk:
      return 200;
    case absl::StatusCode::kInvalidArgument:
      return 400;
    case absl::StatusCode::kUnauthenticated:
      return 401;
    case absl::StatusCode::kPermissionDenied:
      return 403;
    case absl::StatusCode::kNotFound:
      return 404;
    case absl::StatusCode::kResourceExhausted:
    case absl::StatusCode::kUnavailable:
      return 503;
    default:
      return 500;
  }
}

void SendJson(const google::protobuf::Message& message, httplib::Response& res) {
  std::string json;
  google::protobuf::util::JsonPrintOptions options;
  options.always_print_primitive_fields = true;
  (void)google::protobuf::util::MessageToJsonString(message, &json, options);
  res.set_content(json, "application/json");
}

void SendError(const absl::Status& status, httplib::Response& res) {
  google::protobuf::Struct error;
  (*error.mutable_fields())["code"].set_string_value(absl::StatusCodeToString(status.code()));
  (*error.mutable_fields())["message"].set_string_value(std::string(status.message()));
  SendJson(error, res);
  res.status = HttpStatusOf(status.code());
}

std::string CookieToken(const httplib::Request& req) {
  for (absl::string_view part : absl::StrSplit(req.get_header_value("Cookie"), ';')) {
    part = absl::StripAsciiWhitespace(part);
    if (absl::ConsumePrefix(&part, kTokenCookie) && absl::ConsumePrefix(&part, "=")) {
      return std::string(part);
    }
  }
  return "";
}

// The caller's principal: the Authorization header(s) if any, else ?token=
// (a fresh one wins over a stale cookie), else the cookie it set.
absl::StatusOr<std::string> PrincipalOf(const VoService& service, const httplib::Request& req) {
  std::vector<std::string> values;
  for (size_t i = 0; i < req.get_header_value_count("Authorization"); ++i) {
    values.push_back(req.get_header_value("Authorization", i));
  }
  if (values.empty()) {
    std::string token = req.get_param_value("token");
    if (token.empty()) token = CookieToken(req);
    if (!token.empty()) values.push_back(absl::StrCat("Bearer ", token));
  }
  std::vector<absl::string_view> views(values.begin(), values.end());
  return service.AuthenticateHeaders(views);
}

uint64_t FromFrame(const httplib::Request& req) {
  uint64_t from = 0;
  // A browser's EventSource resends the id of the last event it saw.
  if (req.has_header("Last-Event-ID") &&
      absl::SimpleAtoi(req.get_header_value("Last-Event-ID"), &from)) {
    return from + 1;
  }
  if (!absl::SimpleAtoi(req.get_param_value("from_frame"), &from)) from = 0;
  return from;
}

}  // namespace

struct WebServer::Impl {
  WebServerOptions options;
  const VoService* service = nullptr;
  const Metrics* metrics = nullptr;
  std::unique_ptr<httplib::Server> http;
  std::thread thread;
  int port = 0;
  std::atomic<int> viewers{0};
  std::atomic<bool> stopping{false};

  void AddRoutes();
  void ServePage(const char* asset, const httplib::Request& req, httplib::Response& res) const;
  absl::StatusOr<std::shared_ptr<Session>> FindSession(const httplib::Request& req) const;
  void ServeTrajectory(const httplib::Request& req, httplib::Response& res) const;
  void ServeEvents(const httplib::Request& req, httplib::Response& res);
};

void WebServer::Impl::ServePage(const char* asset_name, const httplib::Request& req,
                                httplib::Response& res) const {
  absl::StatusOr<std::string> principal = PrincipalOf(*service, req);
  if (!principal.ok()) return SendError(principal.status(), res);
  if (req.has_param("token")) {
    // The token moves into an HttpOnly cookie and out of the address bar
    // (and the history, and the Referer of anything the page loads).
    res.set_header("Set-Cookie", absl::StrCat(kTokenCookie, "=", req.get_param_value("token"),
                                              "; Path=/; HttpOnly; SameSite=Strict",
                                              options.tls_cert_file.empty() ? "" : "; Secure"));
    res.set_redirect(req.path, 303);
    return;
  }
  const WebAsset* asset = FindWebAsset(asset_name);
  res.set_content(reinterpret_cast<const char*>(asset->data), asset->size, asset->content_type);
}

absl::StatusOr<std::shared_ptr<Session>> WebServer::Impl::FindSession(
    const httplib::Request& req) const {
  absl::StatusOr<std::string> principal = PrincipalOf(*service, req);
  if (!principal.ok()) return principal.status();
  return service->FindOwned(*principal, req.matches[1].str(), nullptr);
}

void WebServer::Impl::ServeTrajectory(const httplib::Request& req, httplib::Response& res) const {
  absl::StatusOr<std::shared_ptr<Session>> session = FindSession(req);
  if (!session.ok()) return SendError(session.status(), res);
  v1::GetTrajectoryResponse response;
  VoService::AppendTrajectory((*session)->trajectory().Snapshot(), FromFrame(req), &response);
  SendJson(response, res);
}

void WebServer::Impl::ServeEvents(const httplib::Request& req, httplib::Response& res) {
  absl::StatusOr<std::shared_ptr<Session>> session = FindSession(req);
  if (!session.ok()) return SendError(session.status(), res);
  if (viewers.fetch_add(1) >= options.max_viewers) {
    viewers.fetch_sub(1);
    return SendError(
        absl::ResourceExhaustedError(absl::StrCat("this server allows ", options.max_viewers,
                                                  " live viewers (--max_viewers)")),
        res);
  }
  auto stream = std::make_shared<WebEventStream>(*session, FromFrame(req));
  stream->Attach();
  res.set_header("Cache-Control", "no-cache");
  res.set_chunked_content_provider(
      "text/event-stream",
      [this, stream](size_t /*offset*/, httplib::DataSink& sink) {
        std::string out;
        const bool more =
            !stopping.load() && stream->NextEvents(kMaxEventsPerWrite, kEventPollInterval, &out);
        if (out.empty()) out = ":\n\n";
        if (!sink.write(out.data(), out.size())) return false;
        if (!more) sink.done();
        return true;
      },
      [this, stream](bool /*success*/) {
        stream->Detach();
        viewers.fetch_sub(1);
      });
}

void WebServer::Impl::AddRoutes() {
  httplib::Server& s = *http;
  s.Get("/", [this](const httplib::Request& req, httplib::Response& res) {
    ServePage("index.html", req, res);
  });
  s.Get(R"(/sessions/([0-9A-Za-z-]{1,80}))",
        [this](const httplib::Request& req, httplib::Response& res) {
          ServePage("session.html", req, res);
        });
  s.Get(R"(/static/([a-z_]{1,40}\.(js|css)))", [](const httplib::Request& req,
                                                  httplib::Response& res) {
    const WebAsset* asset = FindWebAsset(req.matches[1].str());
    if (asset == nullptr) return SendError(absl::NotFoundError("no such file"), res);
    res.set_content(reinterpret_cast<const char*>(asset->data), asset->size, asset->content_type);
  });
  s.Get("/api/sessions", [this](const httplib::Request& req, httplib::Response& res) {
    absl::StatusOr<std::string> principal = PrincipalOf(*service, req);
    if (!principal.ok()) return SendError(principal.status(), res);
    v1::ListSessionsResponse response;
    service->ListSessionsOf(*principal, &response);
    SendJson(response, res);
  });
  s.Get(R"(/api/sessions/([0-9A-Za-z-]{1,80})/trajectory)",
        [this](const httplib::Request& req, httplib::Response& res) { ServeTrajectory(req, res); });
  s.Get(R"(/api/sessions/([0-9A-Za-z-]{1,80})/events)",
        [this](const httplib::Request& req, httplib::Response& res) { ServeEvents(req, res); });
  s.Get("/metrics", [this](const httplib::Request&, httplib::Response& res) {
    res.set_content(metrics->RenderPrometheus(), "text/plain; version=0.0.4; charset=utf-8");
  });
}

namespace {

// Refuses what no page of ours sends before any handler looks at it.
httplib::Server::HandlerResponse CheckLimits(const httplib::Request& req, httplib::Response& res) {
  size_t header_bytes = 0;
  for (const auto& [name, value] : req.headers) header_bytes += name.size() + value.size() + 4;
  if (req.target.size() > kMaxUrlBytes) {
    SendError(absl::InvalidArgumentError("URL too long"), res);
    res.status = 414;
  } else if (header_bytes > kMaxHeaderBytes) {
    SendError(absl::InvalidArgumentError("request headers too large"), res);
    res.status = 431;
  } else {
    // The pages load nothing from elsewhere; the browser may enforce it.
    res.set_header("Content-Security-Policy", "default-src 'self'");
    res.set_header("X-Content-Type-Options", "nosniff");
    return httplib::Server::HandlerResponse::Unhandled;
  }
  return httplib::Server::HandlerResponse::Handled;
}

absl::StatusOr<std::unique_ptr<httplib::Server>> MakeHttpServer(const WebServerOptions& options) {
  if (options.tls_cert_file.empty()) return std::make_unique<httplib::Server>();
  auto https = std::make_unique<httplib::SSLServer>(options.tls_cert_file.c_str(),
                                                    options.tls_key_file.c_str());
  if (!https->is_valid()) {
    return absl::InvalidArgumentError("http_listen: cannot load the TLS certificate or key");
  }
  return https;
}

}  // namespace

WebServer::WebServer(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}

absl::StatusOr<std::unique_ptr<WebServer>> WebServer::Start(const WebServerOptions& options,
                                                            const VoService* service,
                                                            const Metrics* metrics) {
  std::string host;
  int port = 0;
  if (absl::Status s = SplitHostPort(options.listen, &host, &port); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("http_listen: ", s.message()));
  }
  auto impl = std::make_unique<Impl>();
  impl->options = options;
  impl->service = service;
  impl->metrics = metrics;
  absl::StatusOr<std::unique_ptr<httplib::Server>> http = MakeHttpServer(options);
  if (!http.ok()) return http.status();
  impl->http = *std::move(http);
  impl->AddRoutes();
  impl->http->set_pre_routing_handler(CheckLimits);
  impl->http->set_error_handler([](const httplib::Request&, httplib::Response& res) {
    if (res.status == 404 && res.body.empty()) SendError(absl::NotFoundError("no such page"), res);
  });
  // Every live viewer holds a thread for as long as it watches; a few more
  // serve pages and API calls meanwhile.
  const int threads = options.max_viewers + 4;
  impl->http->new_task_queue = [threads] { return new httplib::ThreadPool(threads); };
  impl->port = port == 0 ? impl->http->bind_to_any_port(host.c_str())
                         : (impl->http->bind_to_port(host.c_str(), port) ? port : -1);
  if (impl->port <= 0) {
    return absl::UnavailableError(absl::StrCat("cannot listen for HTTP on ", options.listen));
  }
  Impl* raw = impl.get();
  impl->thread = std::thread([raw] { raw->http->listen_after_bind(); });
  // stop() before the listen loop runs would be lost (see MetricsHttpServer).
  for (int i = 0; i < 5000 && !raw->http->is_running(); ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  return std::unique_ptr<WebServer>(new WebServer(std::move(impl)));
}

WebServer::~WebServer() {
  impl_->stopping.store(true);
  impl_->http->stop();
  if (impl_->thread.joinable()) impl_->thread.join();
}

int WebServer::port() const { return impl_->port; }
int WebServer::num_viewers() const { return impl_->viewers.load(); }

}  // namespace vo::server
