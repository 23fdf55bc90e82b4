#include "grpc_flags.h"

#include <grpcpp/security/credentials.h>

#include <fstream>
#include <sstream>

#include "absl/flags/flag.h"
#include "absl/status/status.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/strip.h"
#include "flags.h"

ABSL_FLAG(std::string, server, "127.0.0.1:50051", "vo_server address, HOST:PORT");
ABSL_FLAG(std::string, tls_ca, "",
          "PEM roots that sign vo_server's certificate: connect with TLS (empty: plaintext)");
ABSL_FLAG(std::string, tls_cert, "",
          "PEM client certificate for mutual TLS (with --tls_key and --tls_ca)");
ABSL_FLAG(std::string, tls_key, "", "PEM private key of --tls_cert");
ABSL_FLAG(std::string, auth_token_file, "",
          "file holding the bearer token sent as 'authorization: Bearer <token>' on every "
          "call (empty: none)");
ABSL_FLAG(double, rpc_timeout_s, 10.0,
          "deadline of one unary call (CreateSession, ListSessions, health), seconds");
ABSL_FLAG(std::string, encoding, "png",
          "stream: image encoding on the wire: png (files as stored, lossless), raw (GRAY8 "
          "pixels) or jpeg (lossy; poses differ slightly from run)");
ABSL_FLAG(int32_t, jpeg_quality, 95, "stream --encoding=jpeg: quality 1..100");
ABSL_FLAG(double, rate_hz, 0.0,
          "stream: frames per second to send (10 = KITTI real time); 0 = as fast as possible");
ABSL_FLAG(int32_t, window, 4,
          "stream: frames in flight (sent, not yet answered); the server reads at most its "
          "--max_frames_in_flight ahead");
ABSL_FLAG(bool, preload, false,
          "stream: load (and encode) every frame before streaming starts, so the client's "
          "decoding neither delays frames nor takes CPU from a server on the same machine "
          "(benchmarks); refused above --preload_max_mb");
ABSL_FLAG(int64_t, preload_max_mb, 2048, "stream --preload: memory limit of the loaded frames");
ABSL_FLAG(double, start_at_unix_s, 0.0,
          "stream: wait until this time (seconds since the Unix epoch) before sending the "
          "first frame, after loading and creating the session; lines up several clients in a "
          "benchmark. 0 = start at once");
ABSL_FLAG(int32_t, max_reconnects, 5,
          "stream: consecutive failed reconnect attempts before giving up (backoff 0.2 s, "
          "doubling to 5 s)");
ABSL_FLAG(std::string, label, "", "stream: session label shown by 'vo_client sessions'");
ABSL_FLAG(bool, keep_session, false,
          "stream: leave the session open on the server afterwards (for watch / "
          "GetTrajectory); by default it is closed");
ABSL_FLAG(std::string, session, "", "watch: session id to follow");
ABSL_FLAG(int64_t, from_frame, -1,
          "watch: first replay the stored poses from this frame index; -1 = live poses only");
ABSL_FLAG(int64_t, max_poses, 0, "watch: stop after this many poses (0 = until the session ends)");

namespace vo::client {

namespace {

absl::StatusOr<std::string> ReadFlagFile(absl::string_view flag, const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    return UsageError(absl::StrCat("--", flag, ": cannot read '", path, "'"));
  }
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

// A PEM file with the wanted block. gRPC's own errors for a wrong file come
// only at the first handshake, as a generic UNAVAILABLE.
absl::StatusOr<std::string> ReadPemFlag(absl::string_view flag, const std::string& path,
                                        absl::string_view block) {
  absl::StatusOr<std::string> text = ReadFlagFile(flag, path);
  if (!text.ok()) return text;
  if (!absl::StrContains(*text, "-----BEGIN ") || !absl::StrContains(*text, block)) {
    return UsageError(absl::StrCat("--", flag, ": '", path, "' holds no PEM ", block));
  }
  return text;
}

}  // namespace

absl::StatusOr<ChannelOptions> ChannelOptionsFromFlags() {
  ChannelOptions options;
  options.target = absl::GetFlag(FLAGS_server);

  const std::string ca = absl::GetFlag(FLAGS_tls_ca);
  const std::string cert = absl::GetFlag(FLAGS_tls_cert);
  const std::string key = absl::GetFlag(FLAGS_tls_key);
  if (cert.empty() != key.empty()) {
    return UsageError("--tls_cert and --tls_key go together");
  }
  if (!cert.empty() && ca.empty()) {
    return UsageError("--tls_cert needs --tls_ca (the roots that sign the server's certificate)");
  }
  if (!ca.empty()) {
    grpc::SslCredentialsOptions ssl;
    absl::StatusOr<std::string> roots = ReadPemFlag("tls_ca", ca, "CERTIFICATE");
    if (!roots.ok()) return roots.status();
    ssl.pem_root_certs = *roots;
    if (!cert.empty()) {
      absl::StatusOr<std::string> chain = ReadPemFlag("tls_cert", cert, "CERTIFICATE");
      if (!chain.ok()) return chain.status();
      absl::StatusOr<std::string> private_key = ReadPemFlag("tls_key", key, "PRIVATE KEY");
      if (!private_key.ok()) return private_key.status();
      ssl.pem_cert_chain = *chain;
      ssl.pem_private_key = *private_key;
    }
    options.credentials = grpc::SslCredentials(ssl);
  }

  const std::string token_file = absl::GetFlag(FLAGS_auth_token_file);
  if (!token_file.empty()) {
    absl::StatusOr<std::string> token = ReadFlagFile("auth_token_file", token_file);
    if (!token.ok()) return token.status();
    // Editors add a final newline; the token itself never has whitespace.
    const absl::string_view trimmed = absl::StripAsciiWhitespace(*token);
    if (trimmed.empty()) {
      return UsageError(absl::StrCat("--auth_token_file: '", token_file, "' is empty"));
    }
    for (char c : trimmed) {
      if (c < 0x21 || c > 0x7e) {
        return UsageError(absl::StrCat("--auth_token_file: '", token_file,
                                       "' must hold one token of printable ASCII without spaces"));
      }
    }
    options.bearer_token = std::string(trimmed);
  }
  return options;
}

absl::Duration RpcTimeoutFromFlags() {
  const double s = absl::GetFlag(FLAGS_rpc_timeout_s);
  return s > 0.0 ? absl::Seconds(s) : absl::Seconds(10);
}

absl::StatusOr<UnaryCallOptions> UnaryCallOptionsFromFlags() {
  absl::StatusOr<ChannelOptions> channel = ChannelOptionsFromFlags();
  if (!channel.ok()) return channel.status();
  return UnaryCallOptions{*std::move(channel), RpcTimeoutFromFlags()};
}

absl::StatusOr<SendFlags> SendFlagsFromFlags() {
  SendFlags out;
  absl::StatusOr<FrameEncoding> encoding = ParseFrameEncoding(absl::GetFlag(FLAGS_encoding));
  if (!encoding.ok()) {
    return UsageError(absl::StrCat("--encoding: ", encoding.status().message()));
  }
  out.encoding = *encoding;
  out.jpeg_quality = absl::GetFlag(FLAGS_jpeg_quality);
  if (out.jpeg_quality < 1 || out.jpeg_quality > 100) {
    return UsageError("--jpeg_quality must be in 1..100");
  }
  out.stream.rate_hz = absl::GetFlag(FLAGS_rate_hz);
  out.stream.window = absl::GetFlag(FLAGS_window);
  out.stream.max_reconnects = absl::GetFlag(FLAGS_max_reconnects);
  if (!(out.stream.rate_hz >= 0.0)) return UsageError("--rate_hz must be >= 0");
  if (out.stream.window < 1 || out.stream.window > 1024) {
    return UsageError("--window must be in 1..1024");
  }
  if (out.stream.max_reconnects < 0) {
    return UsageError("--max_reconnects must be >= 0");
  }
  return out;
}

}  // namespace vo::client
