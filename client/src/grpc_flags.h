#ifndef VO_CLIENT_SRC_GRPC_FLAGS_H_
#define VO_CLIENT_SRC_GRPC_FLAGS_H_

// Flags of the gRPC subcommands (stream, watch, sessions, health, batch;
// batch's own are in batch_command.cc). The flags they share with run
// (--sequence, --gt, --output, --json, ...) are in flags.h.

#include <cstdint>
#include <string>

#include "absl/flags/declare.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "vo/client/grpc_conversion.h"
#include "vo/client/stream_client.h"
#include "vo/client/vo_service_client.h"

ABSL_DECLARE_FLAG(std::string, server);
ABSL_DECLARE_FLAG(std::string, tls_ca);
ABSL_DECLARE_FLAG(std::string, tls_cert);
ABSL_DECLARE_FLAG(std::string, tls_key);
ABSL_DECLARE_FLAG(std::string, auth_token_file);
ABSL_DECLARE_FLAG(double, rpc_timeout_s);
ABSL_DECLARE_FLAG(std::string, encoding);
ABSL_DECLARE_FLAG(int32_t, jpeg_quality);
ABSL_DECLARE_FLAG(double, rate_hz);
ABSL_DECLARE_FLAG(int32_t, window);
ABSL_DECLARE_FLAG(bool, preload);
ABSL_DECLARE_FLAG(int64_t, preload_max_mb);
ABSL_DECLARE_FLAG(double, start_at_unix_s);
ABSL_DECLARE_FLAG(int32_t, max_reconnects);
ABSL_DECLARE_FLAG(std::string, label);
ABSL_DECLARE_FLAG(bool, keep_session);
ABSL_DECLARE_FLAG(std::string, session);
ABSL_DECLARE_FLAG(int64_t, from_frame);
ABSL_DECLARE_FLAG(int64_t, max_poses);

namespace vo::client {

// --server, --tls_ca/--tls_cert/--tls_key and --auth_token_file as channel
// options. InvalidArgument naming the flag for an unreadable or malformed
// file (the commands exit 2 on it, before any call).
absl::StatusOr<ChannelOptions> ChannelOptionsFromFlags();
// --rpc_timeout_s.
absl::Duration RpcTimeoutFromFlags();

// The server, how to reach it, and the deadline of one unary call: the
// channel flags and --rpc_timeout_s.
struct UnaryCallOptions {
  ChannelOptions channel;
  absl::Duration rpc_timeout = absl::Seconds(10);
};
absl::StatusOr<UnaryCallOptions> UnaryCallOptionsFromFlags();

// How the stream and batch commands send frames: --encoding, --jpeg_quality,
// and the StreamOptions of --rate_hz, --window and --max_reconnects (no
// callbacks set). InvalidArgument naming the flag.
struct SendFlags {
  FrameEncoding encoding = FrameEncoding::kPng;
  int jpeg_quality = 95;
  StreamOptions stream;
};
absl::StatusOr<SendFlags> SendFlagsFromFlags();

}  // namespace vo::client

#endif  // VO_CLIENT_SRC_GRPC_FLAGS_H_
