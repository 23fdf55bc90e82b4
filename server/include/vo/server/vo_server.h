#ifndef VO_SERVER_VO_SERVER_H_
#define VO_SERVER_VO_SERVER_H_

#include <grpcpp/channel.h>
#include <grpcpp/security/server_credentials.h>

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"

namespace vo::server {

class Metrics;
class SessionRegistry;

// Everything vo_server's flags control. Defaults are the flag defaults.
struct VoServerOptions {
  // HOST:PORT to listen on; port 0 picks a free port (see VoServer::port()).
  std::string listen = "127.0.0.1:50051";
  // Null: plaintext unless tls_cert_file is set. Set by tests that bring
  // their own credentials; takes precedence over the TLS files.
  std::shared_ptr<grpc::ServerCredentials> credentials;
  // PEM certificate chain and private key: serve TLS instead of plaintext.
  std::string tls_cert_file;
  std::string tls_key_file;
  // PEM roots; set (with TLS): mutual TLS, clients must present a
  // certificate these roots sign.
  std::string tls_client_ca_file;
  // `principal token` lines; set: every vo.v1 call needs
  // `authorization: Bearer <token>` (grpc.health.v1 stays open for probes)
  // and sessions belong to the principal that created them.
  std::string auth_tokens_file;
  // Sessions one principal may hold at once (with auth on; with auth off
  // there is one anonymous principal and only max_sessions applies).
  int max_sessions_per_principal = 8;
  // A Track stream open longer than this ends with DEADLINE_EXCEEDED (the
  // session stays; a new stream resumes it); 0 = no limit.
  int max_stream_duration_s = 0;
  // Threads that decode frames and run the engines; 0 = one per core.
  int workers = 0;
  // Threads inside one engine (StereoOdometryOptions::num_threads). Results
  // do not depend on it; 1 scales best with many sessions.
  int engine_threads = 2;
  int max_sessions = 32;
  int session_idle_timeout_s = 300;
  // Frames of one Track stream read ahead of the answers written.
  int max_frames_in_flight = 4;
  // width * height of one image.
  int64_t max_image_pixels = int64_t{1} << 22;
  // Largest Frame message; 0 = DefaultMaxMessageBytes(max_image_pixels).
  int64_t max_message_bytes = 0;
  // HOST:PORT for Prometheus text on /metrics; empty = no metrics endpoint.
  std::string metrics_listen;
  // HOST:PORT for the web view (pages, JSON API, /metrics; web_server.h);
  // empty = off. HTTPS with tls_cert_file, the token of auth_tokens_file.
  std::string http_listen;
  // Live viewers (event streams) the web view serves at once.
  int max_viewers = 16;
  // Folder for session checkpoints; empty = none. Set: every processed frame
  // and the engine state after it are written there before the frame is
  // answered, and on start the sessions found there are continued, so a
  // killed server loses no session.
  std::string checkpoint_dir;
  // fsync of the checkpoint files, at most this often per session (seconds):
  // a crash of the process loses nothing, a power cut at most this interval.
  double checkpoint_fsync_interval_s = 1.0;
  // Replicas sharing checkpoint_dir: each session has a lease there
  // (server/src/session_lease.h) held by `replica_id` (empty: host, pid and
  // random bits) for `lease_ttl_s` after each renewal. A call for a session
  // this replica lacks adopts it once its lease has run out (its replica
  // died) or was released (drained); a live replica's stays its own.
  std::string replica_id;
  double lease_ttl_s = 2.0;
  // Session affinity for several replicas behind one address. Empty: a
  // single replica (session ids are 32 hex digits, as always). Set to the
  // HOST:PORT clients can reach this replica at (in Kubernetes: the pod IP):
  // new session ids become "<tag>-<32 hex>" with tag = the first 8 hex
  // digits of SHA-256(advertise_address), and a call for a session this
  // replica does not hold but another one owns ends with UNAVAILABLE and the
  // owner's address in the trailing metadata key `x-vo-owner`.
  std::string advertise_address;
  // HOST:PORT of every replica (this one may be listed too), exactly as each
  // advertises itself: the tag -> address map for x-vo-owner. A tag not in
  // it stays NOT_FOUND. Needs advertise_address.
  std::vector<std::string> peer_addresses;
  // HOST:PORT for the Foxglove WebSocket protocol (live view of sessions in
  // Foxglove); empty = off. Plaintext ws:// even with TLS (docs/SERVICE.md).
  std::string foxglove_listen;
  // Foxglove clients connected at once; more are refused at the upgrade.
  int foxglove_max_clients = 8;

  // InvalidArgument naming the bad field.
  absl::Status Validate() const;
  int64_t ResolvedMaxMessageBytes() const;
};

// Two GRAY8 images and a float32 disparity map of `max_image_pixels`, plus
// 64 KiB for the rest of the message: the largest frame a client can
// legitimately send.
int64_t DefaultMaxMessageBytes(int64_t max_image_pixels);

// The running service: gRPC server (vo.v1.VisualOdometry, grpc.health.v1,
// reflection), worker pool, session registry with idle eviction, optional
// metrics endpoint.
//
// Thread-safe. Shutdown() is graceful: health NOT_SERVING, new sessions and
// streams refused with UNAVAILABLE, open Track streams answer the frames
// they have read and end, then the gRPC server stops (in-flight RPCs are
// cancelled at the deadline) and the workers finish.
class VoServer {
 public:
  // InvalidArgument for bad options, Unavailable when an address cannot be
  // bound.
  static absl::StatusOr<std::unique_ptr<VoServer>> Start(const VoServerOptions& options);
  // Shutdown(absl::ZeroDuration()) if still running.
  ~VoServer();

  VoServer(const VoServer&) = delete;
  VoServer& operator=(const VoServer&) = delete;

  int port() const { return port_; }

  int http_port() const;      // 0 without the web view
  int metrics_port() const;   // 0 without a metrics endpoint
  int foxglove_port() const;  // 0 without --foxglove_listen
  const VoServerOptions& options() const { return options_; }

  // A channel to this server that bypasses the network (unit tests).
  std::shared_ptr<grpc::Channel> InProcessChannel();

  // Idempotent; concurrent callers all return once shutdown is complete.
  void Shutdown(absl::Duration grace);
  // Blocks until Shutdown() has completed.
  void Wait();

  // For tests and the metrics endpoint.
  Metrics& metrics();
  SessionRegistry& registry();

 private:
  struct Impl;
  explicit VoServer(const VoServerOptions& options);

  const VoServerOptions options_;
  std::unique_ptr<Impl> impl_;
  int port_ = 0;
};

}  // namespace vo::server

#endif  // VO_SERVER_VO_SERVER_H_
