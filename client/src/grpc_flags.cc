#include "grpc_flags.h"

#include "absl/flags/flag.h"

ABSL_FLAG(std::string, server, "127.0.0.1:50051", "vo_server address, HOST:PORT");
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

ChannelOptions ChannelOptionsFromFlags() {
  ChannelOptions options;
  options.target = absl::GetFlag(FLAGS_server);
  return options;
}

absl::Duration RpcTimeoutFromFlags() {
  const double s = absl::GetFlag(FLAGS_rpc_timeout_s);
  return s > 0.0 ? absl::Seconds(s) : absl::Seconds(10);
}

}  // namespace vo::client
