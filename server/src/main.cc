// vo_server: the gRPC stereo visual odometry service. Parses flags, starts
// VoServer, and shuts it down gracefully on SIGTERM/SIGINT (exit 0).

#include <glog/logging.h>
#include <pthread.h>
#include <signal.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <opencv2/core.hpp>
#include <string>
#include <thread>
#include <vector>

#include "absl/flags/flag.h"
#include "absl/flags/parse.h"
#include "absl/flags/usage.h"
#include "absl/flags/usage_config.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/time/time.h"
#include "vo/server/vo_server.h"

ABSL_FLAG(std::string, listen, "127.0.0.1:50051",
          "HOST:PORT to serve on (0.0.0.0:50051 in a container; port 0 picks a free port)");
ABSL_FLAG(std::string, port_file, "",
          "If set, the bound gRPC port is written to this file once serving (for tests and "
          "scripts; written atomically)");
ABSL_FLAG(int, workers, 0, "Worker threads for decoding and tracking; 0 = one per core");
ABSL_FLAG(int, engine_threads, 2,
          "Threads inside one session's engine (results do not depend on it; 1 scales best "
          "with many sessions)");
ABSL_FLAG(int, max_sessions, 32, "Sessions held at once; more are RESOURCE_EXHAUSTED");
ABSL_FLAG(int, session_idle_timeout_s, 300,
          "Evict a session with no stream and no frame for this long (seconds)");
ABSL_FLAG(int, max_frames_in_flight, 4,
          "Frames of one Track stream read ahead of the answers written (backpressure)");
ABSL_FLAG(int64_t, max_image_pixels, int64_t{1} << 22, "Largest width*height of one image");
ABSL_FLAG(int64_t, max_message_bytes, 0,
          "Largest Frame message in bytes; 0 = derived from --max_image_pixels (two GRAY8 "
          "images + a float disparity map + 64 KiB)");
ABSL_FLAG(std::string, metrics_listen, "",
          "HOST:PORT for Prometheus metrics on /metrics (empty: off)");
ABSL_FLAG(std::string, metrics_port_file, "",
          "If set, the bound metrics port is written to this file (before --port_file)");
ABSL_FLAG(std::string, http_listen, "",
          "HOST:PORT for the web view: live session pages, a JSON API and /metrics (empty: off; "
          "HTTPS with --tls_cert, tokens with --auth_tokens_file)");
ABSL_FLAG(std::string, http_port_file, "",
          "If set, the bound web view port is written to this file (before --port_file)");
ABSL_FLAG(int, max_viewers, 16, "Live viewers (event streams) the web view serves at once");
ABSL_FLAG(double, shutdown_grace_s, 10.0,
          "On SIGTERM/SIGINT, time for open streams to answer their frames before they are "
          "cancelled (seconds)");
ABSL_FLAG(std::string, tls_cert, "",
          "PEM certificate chain: serve TLS (with --tls_key) instead of plaintext");
ABSL_FLAG(std::string, tls_key, "", "PEM private key of --tls_cert (unencrypted)");
ABSL_FLAG(std::string, tls_client_ca, "",
          "PEM roots: mutual TLS, clients must present a certificate they sign (needs "
          "--tls_cert)");
ABSL_FLAG(std::string, auth_tokens_file, "",
          "File of 'principal token' lines ('#' comments): every vo.v1 call needs "
          "'authorization: Bearer <token>' and sessions belong to their creator; "
          "grpc.health.v1 stays open (empty: no auth)");
ABSL_FLAG(int, max_sessions_per_principal, 8,
          "With --auth_tokens_file: sessions one principal may hold at once; more are "
          "RESOURCE_EXHAUSTED");
ABSL_FLAG(int, max_stream_duration_s, 0,
          "A Track stream open this long ends with DEADLINE_EXCEEDED; the session stays and "
          "a new stream resumes it (0: no limit)");
ABSL_FLAG(std::string, checkpoint_dir, "",
          "Write every session to this folder frame by frame and continue the sessions found "
          "there on start, so a killed server loses no session (empty: no checkpoints)");
ABSL_FLAG(double, checkpoint_fsync_interval_s, 1.0,
          "fsync checkpoint files at most this often per session (a killed process loses "
          "nothing; a power cut at most this interval)");
ABSL_FLAG(std::string, replica_id, "",
          "This replica's name in the session leases of a shared --checkpoint_dir (empty: "
          "host, pid and random bits, unique per process)");
ABSL_FLAG(double, lease_ttl_s, 2.0,
          "A session lease lasts this long without renewal: how soon another replica sharing "
          "--checkpoint_dir takes over the sessions of one that died");
ABSL_FLAG(std::string, advertise_address, "",
          "HOST:PORT clients reach this replica at (e.g. the pod IP): new session ids carry "
          "its tag (<8 hex>-<32 hex>) and calls for another replica's session end with "
          "UNAVAILABLE naming the owner in trailing metadata x-vo-owner (empty: single "
          "replica)");
ABSL_FLAG(std::vector<std::string>, peer_addresses, {},
          "Comma-separated HOST:PORT of every replica, each as it advertises itself (this one "
          "may be included): lets a replica name a session's owner; needs "
          "--advertise_address");
ABSL_FLAG(std::string, foxglove_listen, "",
          "HOST:PORT for the Foxglove WebSocket protocol (live sessions in Foxglove); empty = off");
ABSL_FLAG(std::string, foxglove_port_file, "",
          "Write the Foxglove port here (before --port_file), e.g. with --foxglove_listen=HOST:0");
ABSL_FLAG(int, foxglove_max_clients, 8, "Foxglove clients connected at once");
ABSL_FLAG(bool, version, false, "Print the version and exit");

#ifndef VO_VERSION
#define VO_VERSION "unknown"
#endif

namespace {

// Writes `text` to `path` via a temporary file and rename(2), so a reader
// polling for the file never sees it half written.
bool WriteFileAtomically(const std::string& path, const std::string& text) {
  const std::string tmp = path + ".tmp";
  {
    std::ofstream out(tmp, std::ios::trunc);
    if (!(out << text)) return false;
  }
  return std::rename(tmp.c_str(), path.c_str()) == 0;
}

}  // namespace

vo::server::VoServerOptions OptionsFromFlags() {
  vo::server::VoServerOptions options;
  options.listen = absl::GetFlag(FLAGS_listen);
  options.workers = absl::GetFlag(FLAGS_workers);
  options.engine_threads = absl::GetFlag(FLAGS_engine_threads);
  options.max_sessions = absl::GetFlag(FLAGS_max_sessions);
  options.session_idle_timeout_s = absl::GetFlag(FLAGS_session_idle_timeout_s);
  options.max_frames_in_flight = absl::GetFlag(FLAGS_max_frames_in_flight);
  options.max_image_pixels = absl::GetFlag(FLAGS_max_image_pixels);
  options.max_message_bytes = absl::GetFlag(FLAGS_max_message_bytes);
  options.metrics_listen = absl::GetFlag(FLAGS_metrics_listen);
  options.http_listen = absl::GetFlag(FLAGS_http_listen);
  options.max_viewers = absl::GetFlag(FLAGS_max_viewers);
  options.tls_cert_file = absl::GetFlag(FLAGS_tls_cert);
  options.tls_key_file = absl::GetFlag(FLAGS_tls_key);
  options.tls_client_ca_file = absl::GetFlag(FLAGS_tls_client_ca);
  options.auth_tokens_file = absl::GetFlag(FLAGS_auth_tokens_file);
  options.max_sessions_per_principal = absl::GetFlag(FLAGS_max_sessions_per_principal);
  options.max_stream_duration_s = absl::GetFlag(FLAGS_max_stream_duration_s);
  options.checkpoint_dir = absl::GetFlag(FLAGS_checkpoint_dir);
  options.checkpoint_fsync_interval_s = absl::GetFlag(FLAGS_checkpoint_fsync_interval_s);
  options.replica_id = absl::GetFlag(FLAGS_replica_id);
  options.lease_ttl_s = absl::GetFlag(FLAGS_lease_ttl_s);
  options.advertise_address = absl::GetFlag(FLAGS_advertise_address);
  for (const std::string& peer : absl::GetFlag(FLAGS_peer_addresses)) {
    if (!peer.empty()) options.peer_addresses.push_back(peer);  // tolerate "a,,b" and "a,"
  }
  options.foxglove_listen = absl::GetFlag(FLAGS_foxglove_listen);
  options.foxglove_max_clients = absl::GetFlag(FLAGS_foxglove_max_clients);
  return options;
}

// The listeners' ports into the files asked for. The metrics port first:
// --port_file is the "ready" signal tests and scripts wait for, so once it
// exists the other ports must be known too (a test read the metrics file
// between the two writes once).
bool WritePortFiles(const vo::server::VoServer& server) {
  // Empty `path`: nothing asked for, nothing to write.
  const auto write_port = [](const std::string& path, int port, const char* flag) {
    if (path.empty() || WriteFileAtomically(path, absl::StrCat(port, "\n"))) return true;
    LOG(ERROR) << "cannot write --" << flag << " " << path;
    return false;
  };
  return write_port(absl::GetFlag(FLAGS_metrics_port_file), server.metrics_port(),
                    "metrics_port_file") &&
         write_port(absl::GetFlag(FLAGS_http_port_file), server.http_port(), "http_port_file") &&
         write_port(absl::GetFlag(FLAGS_foxglove_port_file), server.foxglove_port(),
                    "foxglove_port_file") &&
         write_port(absl::GetFlag(FLAGS_port_file), server.port(), "port_file");
}

int main(int argc, char** argv) {
  // Block the shutdown signals before any thread exists (gRPC, OpenCV and
  // glog start threads), so every thread inherits the mask and only the
  // sigwait thread below receives them. This also works as PID 1 in a
  // container, where there is no default SIGTERM action.
  sigset_t shutdown_signals;
  sigemptyset(&shutdown_signals);
  sigaddset(&shutdown_signals, SIGTERM);
  sigaddset(&shutdown_signals, SIGINT);
  pthread_sigmask(SIG_BLOCK, &shutdown_signals, nullptr);

  absl::SetProgramUsageMessage(
      "the gRPC stereo visual odometry service (vo.v1).\n"
      "Usage: vo_server [--listen=HOST:PORT] [--port_file=FILE] [flags]");
  absl::FlagsUsageConfig usage;
  // --help lists the flags of this file (absl's default matches file names
  // against the program name).
  usage.contains_help_flags = [](absl::string_view path) {
    return absl::EndsWith(path, "server/src/main.cc");
  };
  absl::SetFlagsUsageConfig(usage);
  absl::ParseCommandLine(argc, argv);
  if (absl::GetFlag(FLAGS_version)) {
    std::cout << "vo_server " << VO_VERSION << "\n";
    return 0;
  }
  FLAGS_logtostderr = true;
  google::InitGoogleLogging(argv[0]);
  // Sessions run in parallel on the worker pool; OpenCV's own threads on
  // top would oversubscribe the cores.
  cv::setNumThreads(1);

  const vo::server::VoServerOptions options = OptionsFromFlags();
  const double grace_s = absl::GetFlag(FLAGS_shutdown_grace_s);
  if (!(grace_s >= 0.0)) {
    LOG(ERROR) << "--shutdown_grace_s is " << grace_s << ", expected >= 0";
    return 2;
  }

  absl::StatusOr<std::unique_ptr<vo::server::VoServer>> server =
      vo::server::VoServer::Start(options);
  if (!server.ok()) {
    LOG(ERROR) << "cannot start: " << server.status();
    return server.status().code() == absl::StatusCode::kInvalidArgument ? 2 : 1;
  }
  if (!WritePortFiles(**server)) {
    (*server)->Shutdown(absl::ZeroDuration());
    return 1;
  }

  vo::server::VoServer* raw = server->get();
  std::thread signal_thread([raw, &shutdown_signals, grace_s] {
    int signal = 0;
    sigwait(&shutdown_signals, &signal);
    LOG(INFO) << "received " << (signal == SIGTERM ? "SIGTERM" : "SIGINT")
              << ": draining, then exiting";
    raw->Shutdown(absl::Seconds(grace_s));
  });
  raw->Wait();
  signal_thread.join();
  server->reset();
  return 0;
}
