#include "vo/server/vo_server.h"

#include <glog/logging.h>
#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/grpcpp.h>
#include <grpcpp/health_check_service_interface.h>
#include <malloc.h>

#include <algorithm>
#include <chrono>
#include <climits>
#include <condition_variable>
#include <mutex>
#include <thread>
#include <utility>

#include "absl/strings/str_cat.h"
#include "auth.h"
#include "foxglove_server.h"
#include "metrics.h"
#include "session.h"
#include "session_lease.h"
#include "session_registry.h"
#include "tls.h"
#include "vo_service.h"
#include "web_server.h"
#include "worker_pool.h"

namespace vo::server {
namespace {

// Keepalive, tuned with the client (client/src/grpc_channel.cc) so a dead
// Wi-Fi link is noticed within ~15 s: ping after 10 s without traffic, give
// up 5 s later. The server pings its clients on the same schedule (so it
// drops streams of a robot that vanished) and accepts client pings as often
// as every 5 s, with or without calls, never counting them as abuse.
constexpr int kKeepaliveTimeMs = 10000;
constexpr int kKeepaliveTimeoutMs = 5000;
constexpr int kMinClientPingIntervalMs = 5000;

void EnableHealthAndReflectionOnce() {
  static std::once_flag once;
  std::call_once(once, [] {
    // Both are process-wide switches that apply to servers built afterwards.
    grpc::EnableDefaultHealthCheckService(true);
    grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  });
}

absl::StatusOr<std::unique_ptr<FoxgloveServer>> StartFoxglove(
    const VoServerOptions& options, std::shared_ptr<const TokenTable> tokens,
    SessionRegistry* registry, bool grpc_uses_tls) {
  FoxgloveServerOptions foxglove_options;
  foxglove_options.listen = options.foxglove_listen;
  foxglove_options.max_clients = options.foxglove_max_clients;
  foxglove_options.tokens = std::move(tokens);
  absl::StatusOr<std::unique_ptr<FoxgloveServer>> foxglove =
      FoxgloveServer::Start(foxglove_options, registry);
  if (!foxglove.ok()) return foxglove.status();
  if (grpc_uses_tls) {
    LOG(WARNING) << "--foxglove_listen serves plaintext ws:// although gRPC uses TLS: keep it on "
                    "a trusted network or behind a TLS proxy (docs/SERVICE.md)";
  }
  LOG(INFO) << "Foxglove WebSocket on port " << (*foxglove)->port();
  return foxglove;
}

// Leases in the checkpoint folder, so replicas sharing it never run one
// session twice and adopt a dead one's sessions.
std::unique_ptr<SessionLeases> StartLeases(const VoServerOptions& options,
                                           SessionRegistry* registry) {
  SessionLeasesOptions lease_options;
  lease_options.owner = options.replica_id.empty() ? DefaultLeaseOwner() : options.replica_id;
  lease_options.ttl = absl::Seconds(options.lease_ttl_s);
  // Another replica runs it now: forget it here without touching its files.
  lease_options.on_lost = [registry](const std::vector<std::string>& ids) {
    for (const std::string& id : ids) (void)registry->Remove(id);
  };
  auto leases = std::make_unique<SessionLeases>(std::move(lease_options));
  LOG(INFO) << "session leases in " << options.checkpoint_dir << " as replica " << leases->owner()
            << ", ttl " << absl::FormatDuration(leases->ttl());
  return leases;
}

}  // namespace

absl::Status VoServerOptions::Validate() const {
  auto bad = [](absl::string_view field, auto value, absl::string_view expectation) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, " is ", value, ", expected ", expectation));
  };
  if (listen.empty()) return absl::InvalidArgumentError("listen is empty, expected HOST:PORT");
  if (workers < 0 || workers > 1024) return bad("workers", workers, "0 (one per core) .. 1024");
  if (engine_threads < 1 || engine_threads > 64)
    return bad("engine_threads", engine_threads, "1..64");
  if (max_sessions < 1) return bad("max_sessions", max_sessions, ">= 1");
  if (session_idle_timeout_s < 1) {
    return bad("session_idle_timeout_s", session_idle_timeout_s, ">= 1");
  }
  if (max_frames_in_flight < 1 || max_frames_in_flight > 1024) {
    return bad("max_frames_in_flight", max_frames_in_flight, "1..1024");
  }
  if (max_image_pixels < 1 || max_image_pixels > (int64_t{1} << 28)) {
    return bad("max_image_pixels", max_image_pixels, "1..268435456");
  }
  if (max_message_bytes < 0 || max_message_bytes > INT_MAX) {
    return bad("max_message_bytes", max_message_bytes, "0 (derived) .. 2147483647");
  }
  if (max_sessions_per_principal < 1) {
    return bad("max_sessions_per_principal", max_sessions_per_principal, ">= 1");
  }
  if (!(checkpoint_fsync_interval_s >= 0.0) || checkpoint_fsync_interval_s > 3600.0) {
    return bad("checkpoint_fsync_interval_s", checkpoint_fsync_interval_s, "0..3600");
  }
  // The lease file is one space-separated line (session_lease.h).
  if (replica_id.find_first_of(" \t\r\n") != std::string::npos) {
    return absl::InvalidArgumentError(
        absl::StrCat("replica_id is '", replica_id, "', expected a name without whitespace"));
  }
  if (!(lease_ttl_s >= 0.2) || lease_ttl_s > 600.0) {
    return bad("lease_ttl_s", lease_ttl_s, "0.2..600");
  }
  if (max_stream_duration_s < 0) {
    return bad("max_stream_duration_s", max_stream_duration_s, ">= 0 (0 = no limit)");
  }
  if (tls_cert_file.empty() != tls_key_file.empty()) {
    return absl::InvalidArgumentError("tls_cert and tls_key go together (set both or neither)");
  }
  if (!tls_client_ca_file.empty() && tls_cert_file.empty()) {
    return absl::InvalidArgumentError(
        "tls_client_ca needs tls_cert and tls_key (mutual TLS is on top of TLS)");
  }
  // A replica address ends up in clients' x-vo-owner: it must be dialable.
  auto check_address = [](absl::string_view field, const std::string& address) {
    std::string host;
    int port = 0;
    if (!SplitHostPort(address, &host, &port).ok() || host.empty() || port == 0) {
      return absl::InvalidArgumentError(
          absl::StrCat(field, " has '", address, "', expected HOST:PORT with a port in 1..65535"));
    }
    return absl::OkStatus();
  };
  if (!advertise_address.empty()) {
    if (absl::Status s = check_address("advertise_address", advertise_address); !s.ok()) {
      return s;
    }
  }
  for (const std::string& peer : peer_addresses) {
    if (absl::Status s = check_address("peer_addresses", peer); !s.ok()) return s;
  }
  if (absl::StatusOr<ReplicaMap> replicas = ReplicaMap::Create(advertise_address, peer_addresses);
      !replicas.ok()) {
    return replicas.status();
  }
  if (!metrics_listen.empty()) {
    std::string host;
    int port = 0;
    if (absl::Status s = SplitHostPort(metrics_listen, &host, &port); !s.ok()) {
      return absl::InvalidArgumentError(absl::StrCat("metrics_listen: ", s.message()));
    }
  }
  if (!http_listen.empty()) {
    std::string host;
    int port = 0;
    if (absl::Status s = SplitHostPort(http_listen, &host, &port); !s.ok()) {
      return absl::InvalidArgumentError(absl::StrCat("http_listen: ", s.message()));
    }
  }
  if (max_viewers < 0) return absl::InvalidArgumentError("max_viewers must be >= 0");
  if (foxglove_max_clients < 1) return bad("foxglove_max_clients", foxglove_max_clients, ">= 1");
  return absl::OkStatus();
}

int64_t DefaultMaxMessageBytes(int64_t max_image_pixels) {
  const int64_t bytes = max_image_pixels * (1 + 1 + 4) + (int64_t{64} << 10);
  return std::min<int64_t>(bytes, INT_MAX);
}

int64_t VoServerOptions::ResolvedMaxMessageBytes() const {
  return max_message_bytes > 0 ? max_message_bytes : DefaultMaxMessageBytes(max_image_pixels);
}

namespace {

// What Start reads from files before any thread starts, so a bad file is a
// startup error: the TLS credentials and the token table (both may be null).
struct Security {
  std::shared_ptr<grpc::ServerCredentials> credentials;
  std::shared_ptr<const TokenTable> tokens;
};

}  // namespace

struct VoServer::Impl {
  std::unique_ptr<Metrics> metrics;
  // Before checkpoints and registry: both call it until they are destroyed.
  std::unique_ptr<SessionLeases> leases;
  std::unique_ptr<CheckpointStore> checkpoints;
  std::unique_ptr<WorkerPool> pool;
  std::unique_ptr<SessionRegistry> registry;
  std::unique_ptr<VoService> service;
  std::unique_ptr<grpc::Server> server;
  std::unique_ptr<MetricsHttpServer> metrics_http;
  std::unique_ptr<WebServer> web;
  std::unique_ptr<FoxgloveServer> foxglove;
  std::thread reaper;

  std::mutex mu;
  std::condition_variable cv;
  bool stop_reaper = false;
  bool shutdown_started = false;
  bool shutdown_done = false;

  // Metrics, the worker pool, the registry, checkpoints and leases, and the
  // service over them; fills *registry_options (for the reaper and the log).
  absl::Status StartService(const VoServerOptions& options, const Security& security,
                            int64_t max_message_bytes, SessionRegistryOptions* registry_options);
  // /metrics, the web view and the Foxglove endpoint, each when asked for.
  absl::Status StartListeners(const VoServerOptions& options, const Security& security);

  void ReaperLoop(absl::Duration idle_timeout) {
    // Eviction is checked a few times per timeout, at most once a second.
    const absl::Duration period =
        std::clamp(idle_timeout / 4, absl::Milliseconds(100), absl::Seconds(1));
    uint64_t trimmed_at = Session::num_destroyed();
    std::unique_lock<std::mutex> lock(mu);
    while (!stop_reaper) {
      cv.wait_for(lock, absl::ToChronoMilliseconds(period));
      if (stop_reaper) break;
      lock.unlock();
      registry->EvictIdle(absl::Now());
      // A freed engine leaves megabytes of free chunks in glibc's per-thread
      // arenas; hand them back so RSS follows the number of sessions.
      if (const uint64_t destroyed = Session::num_destroyed(); destroyed != trimmed_at) {
        trimmed_at = destroyed;
        malloc_trim(0);
      }
      lock.lock();
    }
  }
};

VoServer::VoServer(const VoServerOptions& options)
    : options_(options), impl_(std::make_unique<Impl>()) {}

namespace {

absl::StatusOr<Security> LoadSecurity(const VoServerOptions& options) {
  Security security;
  security.credentials = options.credentials;
  if (security.credentials == nullptr && !options.tls_cert_file.empty()) {
    absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> tls = MakeServerTlsCredentials(
        TlsFiles{options.tls_cert_file, options.tls_key_file, options.tls_client_ca_file});
    if (!tls.ok()) return tls.status();
    security.credentials = *std::move(tls);
  }
  if (!options.auth_tokens_file.empty()) {
    absl::StatusOr<TokenTable> table = TokenTable::LoadFile(options.auth_tokens_file);
    if (!table.ok()) {
      return absl::InvalidArgumentError(
          absl::StrCat("--auth_tokens_file: ", table.status().message()));
    }
    security.tokens = std::make_shared<const TokenTable>(*std::move(table));
  }
  return security;
}

SessionRegistryOptions RegistryOptions(const VoServerOptions& options, bool with_auth,
                                       const ReplicaMap& replicas) {
  SessionRegistryOptions registry_options;
  registry_options.max_sessions = options.max_sessions;
  registry_options.idle_timeout = absl::Seconds(options.session_idle_timeout_s);
  // Without auth every session is the anonymous principal's: only the
  // global limit applies, as before auth existed.
  registry_options.max_sessions_per_principal = with_auth ? options.max_sessions_per_principal : 0;
  registry_options.replica_tag = replicas.self_tag();
  return registry_options;
}

void ConfigureGrpc(const VoServerOptions& options, const Security& security,
                   int64_t max_message_bytes, grpc::ServerBuilder* builder, int* port) {
  builder->AddListeningPort(
      options.listen,
      security.credentials != nullptr ? security.credentials : grpc::InsecureServerCredentials(),
      port);
  builder->SetMaxReceiveMessageSize(static_cast<int>(max_message_bytes));
  builder->AddChannelArgument(GRPC_ARG_KEEPALIVE_TIME_MS, kKeepaliveTimeMs);
  builder->AddChannelArgument(GRPC_ARG_KEEPALIVE_TIMEOUT_MS, kKeepaliveTimeoutMs);
  builder->AddChannelArgument(GRPC_ARG_KEEPALIVE_PERMIT_WITHOUT_CALLS, 1);
  builder->AddChannelArgument(GRPC_ARG_HTTP2_MIN_RECV_PING_INTERVAL_WITHOUT_DATA_MS,
                              kMinClientPingIntervalMs);
  builder->AddChannelArgument(GRPC_ARG_HTTP2_MAX_PING_STRIKES, 0);
  builder->AddChannelArgument(GRPC_ARG_HTTP2_MAX_PINGS_WITHOUT_DATA, 0);
}

}  // namespace

absl::Status VoServer::Impl::StartService(const VoServerOptions& options, const Security& security,
                                          int64_t max_message_bytes,
                                          SessionRegistryOptions* registry_options) {
  const int workers = options.workers > 0
                          ? options.workers
                          : std::max(1, static_cast<int>(std::thread::hardware_concurrency()));
  metrics = std::make_unique<Metrics>();
  pool = std::make_unique<WorkerPool>(workers);
  // Validate() has built it once already.
  absl::StatusOr<ReplicaMap> replicas =
      ReplicaMap::Create(options.advertise_address, options.peer_addresses);
  if (!replicas.ok()) return replicas.status();
  *registry_options = RegistryOptions(options, security.tokens != nullptr, *replicas);
  registry = std::make_unique<SessionRegistry>(*registry_options, metrics.get(),
                                               [] { return absl::Now(); });
  VoServiceOptions service_options;
  service_options.limits.max_frames_in_flight = options.max_frames_in_flight;
  service_options.limits.max_image_pixels = options.max_image_pixels;
  service_options.limits.max_message_bytes = max_message_bytes;
  service_options.limits.session_idle_timeout_s = options.session_idle_timeout_s;
  service_options.engine_defaults.num_threads = options.engine_threads;
  service_options.tokens = security.tokens;
  service_options.replicas = *std::move(replicas);
  service_options.max_stream_duration = absl::Seconds(options.max_stream_duration_s);
  if (!options.checkpoint_dir.empty()) {
    absl::StatusOr<std::unique_ptr<CheckpointStore>> store = CheckpointStore::Open(
        options.checkpoint_dir, absl::Seconds(options.checkpoint_fsync_interval_s));
    if (!store.ok()) {
      return absl::InvalidArgumentError(
          absl::StrCat("--checkpoint_dir: ", store.status().message()));
    }
    checkpoints = *std::move(store);
    service_options.checkpoints = checkpoints.get();
    leases = StartLeases(options, registry.get());
    checkpoints->EnableLeases(leases.get());
    service_options.adopt_sessions = true;
  }
  service = std::make_unique<VoService>(service_options, registry.get(), pool.get(), metrics.get());
  if (checkpoints != nullptr) {
    const int restored = service->RestoreCheckpoints();
    LOG(INFO) << "checkpoints in " << options.checkpoint_dir << ": " << restored
              << " session(s) continued";
  }
  return absl::OkStatus();
}

absl::Status VoServer::Impl::StartListeners(const VoServerOptions& options,
                                            const Security& security) {
  if (!options.metrics_listen.empty()) {
    absl::StatusOr<std::unique_ptr<MetricsHttpServer>> http =
        MetricsHttpServer::Start(options.metrics_listen, metrics.get());
    if (!http.ok()) return http.status();
    metrics_http = *std::move(http);
  }
  if (!options.http_listen.empty()) {
    absl::StatusOr<std::unique_ptr<WebServer>> started =
        WebServer::Start(WebServerOptions{options.http_listen, options.tls_cert_file,
                                          options.tls_key_file, options.max_viewers},
                         service.get(), metrics.get());
    if (!started.ok()) return started.status();
    web = *std::move(started);
    LOG(INFO) << "web view on " << options.http_listen << " (port " << web->port() << ")";
  }
  if (!options.foxglove_listen.empty()) {
    absl::StatusOr<std::unique_ptr<FoxgloveServer>> started =
        StartFoxglove(options, security.tokens, registry.get(), security.credentials != nullptr);
    if (!started.ok()) return started.status();
    foxglove = *std::move(started);
  }
  return absl::OkStatus();
}

absl::StatusOr<std::unique_ptr<VoServer>> VoServer::Start(const VoServerOptions& options) {
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  absl::StatusOr<Security> security = LoadSecurity(options);
  if (!security.ok()) return security.status();

  std::unique_ptr<VoServer> server(new VoServer(options));
  Impl& impl = *server->impl_;
  const int64_t max_message_bytes = options.ResolvedMaxMessageBytes();
  SessionRegistryOptions registry_options;
  if (absl::Status s = impl.StartService(options, *security, max_message_bytes, &registry_options);
      !s.ok()) {
    return s;
  }

  EnableHealthAndReflectionOnce();
  grpc::ServerBuilder builder;
  int port = 0;
  ConfigureGrpc(options, *security, max_message_bytes, &builder, &port);
  builder.RegisterService(impl.service.get());
  impl.server = builder.BuildAndStart();
  if (impl.server == nullptr || port == 0) {
    impl.pool->Shutdown();
    return absl::UnavailableError(absl::StrCat("cannot listen on ", options.listen));
  }
  server->port_ = port;
  grpc::HealthCheckServiceInterface* health = impl.server->GetHealthCheckService();
  if (health != nullptr) {
    health->SetServingStatus(true);
    health->SetServingStatus(vo::v1::VisualOdometry::service_full_name(), true);
  }
  if (absl::Status s = impl.StartListeners(options, *security); !s.ok()) {
    impl.server->Shutdown(std::chrono::system_clock::now());
    impl.pool->Shutdown();
    return s;
  }

  impl.reaper =
      std::thread([&impl, timeout = registry_options.idle_timeout] { impl.ReaperLoop(timeout); });
  LOG(INFO) << "vo_server listening on " << options.listen << " (port " << port << "), "
            << impl.pool->num_threads() << " workers, " << options.engine_threads
            << " engine threads, "
            << "max " << options.max_sessions << " sessions, " << options.max_frames_in_flight
            << " frames in flight, messages up to " << max_message_bytes << " bytes, "
            << (security->credentials == nullptr     ? "plaintext"
                : options.tls_client_ca_file.empty() ? "TLS"
                                                     : "mutual TLS")
            << (security->tokens != nullptr
                    ? absl::StrCat(", bearer-token auth (", security->tokens->size(), " tokens)")
                    : std::string(", no auth"))
            << (impl.metrics_http != nullptr
                    ? absl::StrCat(", metrics on port ", impl.metrics_http->port())
                    : std::string())
            << (options.advertise_address.empty()
                    ? std::string()
                    : absl::StrCat(", replica ", registry_options.replica_tag, " advertised as ",
                                   options.advertise_address, " (", options.peer_addresses.size(),
                                   " peer addresses)"));
  return server;
}

VoServer::~VoServer() { Shutdown(absl::ZeroDuration()); }

int VoServer::metrics_port() const {
  return impl_->metrics_http != nullptr ? impl_->metrics_http->port() : 0;
}

int VoServer::http_port() const { return impl_->web != nullptr ? impl_->web->port() : 0; }
int VoServer::foxglove_port() const {
  return impl_->foxglove != nullptr ? impl_->foxglove->port() : 0;
}

std::shared_ptr<grpc::Channel> VoServer::InProcessChannel() {
  return impl_->server->InProcessChannel(grpc::ChannelArguments());
}

Metrics& VoServer::metrics() { return *impl_->metrics; }
SessionRegistry& VoServer::registry() { return *impl_->registry; }

void VoServer::Shutdown(absl::Duration grace) {
  Impl& impl = *impl_;
  {
    std::unique_lock<std::mutex> lock(impl.mu);
    if (impl.shutdown_started) {
      impl.cv.wait(lock, [&impl] { return impl.shutdown_done; });
      return;
    }
    impl.shutdown_started = true;
  }
  const absl::Time deadline = absl::Now() + grace;
  LOG(INFO) << "shutting down (grace " << absl::FormatDuration(grace) << ")";
  if (grpc::HealthCheckServiceInterface* health = impl.server->GetHealthCheckService()) {
    health->SetServingStatus(false);
  }
  // Viewers go first: they only watch, and their watchers leave the sessions.
  if (impl.foxglove != nullptr) impl.foxglove->Stop();
  impl.registry->StartDraining();
  impl.service->StartDraining();
  // Track streams answer what they have read and end by themselves; while
  // they do, health reports NOT_SERVING and new work gets UNAVAILABLE.
  if (!impl.service->WaitForStreamsToEnd(deadline)) {
    LOG(WARNING) << "streams still open at the shutdown deadline: cancelling them";
  }
  // Every answered frame is checkpointed: give the sessions up now, so
  // another replica continues them without waiting for the leases to run out.
  if (impl.leases != nullptr) {
    impl.leases->StopRenewing();
    impl.leases->ReleaseAll();
  }
  // Unary calls still running get until the deadline, then are cancelled.
  impl.server->Shutdown(absl::ToChronoTime(std::max(deadline, absl::Now())));
  impl.server->Wait();
  {
    std::lock_guard<std::mutex> lock(impl.mu);
    impl.stop_reaper = true;
    impl.cv.notify_all();
  }
  if (impl.reaper.joinable()) impl.reaper.join();
  impl.metrics_http.reset();
  impl.web.reset();
  impl.pool->Shutdown();
  LOG(INFO) << "shutdown complete";
  {
    std::lock_guard<std::mutex> lock(impl.mu);
    impl.shutdown_done = true;
    impl.cv.notify_all();
  }
}

void VoServer::Wait() {
  std::unique_lock<std::mutex> lock(impl_->mu);
  impl_->cv.wait(lock, [this] { return impl_->shutdown_done; });
}

}  // namespace vo::server
