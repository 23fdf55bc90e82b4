#include "foxglove_server.h"

#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "foxglove_messages.h"
#include "metrics.h"
#include "session.h"
#include "session_registry.h"
#include "worker_pool.h"

namespace vo::server {
namespace {

using Json = nlohmann::json;

// A WebSocket client on a blocking socket, so the test decides when it reads
// (a browser tab in the background, a viewer on a slow link).
class RawWebSocket {
 public:
  ~RawWebSocket() {
    if (fd_ >= 0) close(fd_);
  }

  // The HTTP status of the upgrade (101 when accepted).
  int Connect(int port) {
    fd_ = socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in address{};
    address.sin_family = AF_INET;
    address.sin_port = htons(static_cast<uint16_t>(port));
    address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (connect(fd_, reinterpret_cast<sockaddr*>(&address), sizeof(address)) != 0) return 0;
    WriteAll(absl::StrCat("GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\n",
                          "Connection: Upgrade\r\nSec-WebSocket-Version: 13\r\n",
                          "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n",
                          "Sec-WebSocket-Protocol: foxglove.websocket.v1\r\n\r\n"));
    while (buffer_.find("\r\n\r\n") == std::string::npos) {
      if (!ReadSome(absl::Seconds(5))) return 0;
    }
    const size_t end = buffer_.find("\r\n\r\n") + 4;
    const int status = std::atoi(buffer_.substr(9, 3).c_str());
    buffer_.erase(0, end);
    return status;
  }

  // Client frames are masked (RFC 6455 5.3); a zero key keeps the payload as is.
  void SendText(const std::string& text) {
    std::string frame = {static_cast<char>(0x81)};
    if (text.size() < 126) {
      frame.push_back(static_cast<char>(0x80 | text.size()));
    } else {
      frame.push_back(static_cast<char>(0x80 | 126));
      frame.push_back(static_cast<char>(text.size() >> 8));
      frame.push_back(static_cast<char>(text.size() & 0xff));
    }
    frame.append(4, '\0');
    WriteAll(frame + text);
  }

  struct Frame {
    int opcode = 0;
    std::string payload;
  };
  // Every frame until nothing arrives for `quiet`.
  std::vector<Frame> ReadUntilQuiet(absl::Duration quiet) {
    std::vector<Frame> frames;
    while (true) {
      Frame frame;
      while (!TakeFrame(&frame)) {
        if (!ReadSome(quiet)) return frames;
      }
      frames.push_back(std::move(frame));
    }
  }

 private:
  void WriteAll(const std::string& data) {
    size_t sent = 0;
    while (sent < data.size()) {
      const ssize_t n = send(fd_, data.data() + sent, data.size() - sent, 0);
      ASSERT_GT(n, 0);
      sent += static_cast<size_t>(n);
    }
  }

  bool ReadSome(absl::Duration timeout) {
    pollfd p{fd_, POLLIN, 0};
    if (poll(&p, 1, static_cast<int>(absl::ToInt64Milliseconds(timeout))) <= 0) return false;
    char chunk[1 << 16];
    const ssize_t n = recv(fd_, chunk, sizeof(chunk), 0);
    if (n <= 0) return false;
    buffer_.append(chunk, static_cast<size_t>(n));
    return true;
  }

  // Server frames are unmasked and, from this server, never fragmented.
  bool TakeFrame(Frame* frame) {
    if (buffer_.size() < 2) return false;
    const auto byte = [this](size_t i) { return static_cast<uint8_t>(buffer_[i]); };
    uint64_t length = byte(1) & 0x7f;
    size_t header = 2;
    if (length == 126 || length == 127) {
      const size_t bytes = length == 126 ? 2 : 8;
      if (buffer_.size() < 2 + bytes) return false;
      length = 0;
      for (size_t i = 0; i < bytes; ++i) length = (length << 8) | byte(2 + i);
      header += bytes;
    }
    if (buffer_.size() < header + length) return false;
    frame->opcode = byte(0) & 0x0f;
    frame->payload = buffer_.substr(header, length);
    buffer_.erase(0, header + length);
    return true;
  }

  int fd_ = -1;
  std::string buffer_;
};

class FoxgloveServerTest : public ::testing::Test {
 protected:
  FoxgloveServerTest()
      : registry_(SessionRegistryOptions{}, &metrics_, [] { return absl::Now(); }) {}

  // A session with `num_poses` stored poses, as a checkpoint restores them.
  std::shared_ptr<Session> AddSession(int num_poses) {
    SessionConfig config;
    config.rig.fx = config.rig.fy = 400.0;
    config.rig.cx = 160.0;
    config.rig.cy = 120.0;
    config.rig.baseline_m = 0.5;
    config.rig.image_size = cv::Size(320, 240);
    config.input_size = config.rig.image_size;
    auto engine = StereoOdometry::Create(config.rig);
    EXPECT_TRUE(engine.ok()) << engine.status();
    absl::StatusOr<std::string> id = registry_.NewSessionId();
    EXPECT_TRUE(id.ok());
    auto session = std::make_shared<Session>(*id, config, *std::move(engine), &pool_, &metrics_,
                                             [] { return absl::Now(); });
    std::vector<TrajectoryEntry> trajectory(num_poses);
    for (int i = 0; i < num_poses; ++i) {
      trajectory[i].frame_index = static_cast<uint64_t>(i);
      trajectory[i].result.timestamp_ns = int64_t{100'000'000} * i;
      trajectory[i].result.world_from_cam.translation.z() = 0.5 * i;
      trajectory[i].result.message = std::string(1000, 'x');  // big /stats messages
    }
    EXPECT_TRUE(session->RestoreCheckpoint(trajectory, "").ok());
    EXPECT_TRUE(registry_.Insert(session).ok());
    return session;
  }

  Metrics metrics_;
  WorkerPool pool_{1};
  SessionRegistry registry_;
};

TEST_F(FoxgloveServerTest, ViewerThatStopsReadingResumesAtTheNewestPose) {
  constexpr int kNumPoses = 50000;  // about 60 MB of /stats, far beyond socket buffers
  AddSession(kNumPoses);
  FoxgloveServerOptions options;
  options.listen = "127.0.0.1:0";
  options.max_queued_bytes = 64 << 10;
  options.poll_interval = absl::Milliseconds(50);
  absl::StatusOr<std::unique_ptr<FoxgloveServer>> server =
      FoxgloveServer::Start(options, &registry_);
  ASSERT_TRUE(server.ok()) << server.status();

  RawWebSocket viewer;
  ASSERT_EQ(viewer.Connect((*server)->port()), 101);
  std::vector<RawWebSocket::Frame> hello = viewer.ReadUntilQuiet(absl::Milliseconds(300));
  ASSERT_EQ(hello.size(), 2u);  // serverInfo, advertise
  uint32_t stats_channel = 0;
  const Json advertise = Json::parse(hello[1].payload);
  for (const Json& c : advertise["channels"]) {
    if (c["schemaName"] == "vo.TrackStats") stats_channel = c["id"].get<uint32_t>();
  }
  ASSERT_NE(stats_channel, 0u);
  viewer.SendText(
      Json({{"op", "subscribe"}, {"subscriptions", {{{"id", 7}, {"channelId", stats_channel}}}}})
          .dump());
  // Stalled for a while: the server must not queue the rest of the run for it.
  absl::SleepFor(absl::Seconds(1));
  std::vector<RawWebSocket::Frame> frames = viewer.ReadUntilQuiet(absl::Milliseconds(500));

  std::vector<uint64_t> indices;
  for (const RawWebSocket::Frame& f : frames) {
    ASSERT_EQ(f.opcode, 2);  // binary message data
    ASSERT_GE(f.payload.size(), 13u);
    indices.push_back(Json::parse(f.payload.substr(13))["frame_index"].get<uint64_t>());
  }
  ASSERT_GE(indices.size(), 2u);
  EXPECT_EQ(indices.front(), 0u);
  EXPECT_EQ(indices.back(), static_cast<uint64_t>(kNumPoses - 1));  // the newest pose
  EXPECT_LT(indices.size(), static_cast<size_t>(kNumPoses / 2)) << "the lagging viewer was sent "
                                                                   "most of the run";
  for (size_t i = 1; i < indices.size(); ++i) ASSERT_GT(indices[i], indices[i - 1]);
  RecordProperty("poses_received", static_cast<int>(indices.size()));
  std::cout << "stalled viewer: " << indices.size() << " of " << kNumPoses << " poses, last frame "
            << indices.back() << "\n";
  (*server)->Stop();
}

}  // namespace
}  // namespace vo::server
