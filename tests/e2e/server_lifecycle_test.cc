// vo_server as operators see it: health, limits, idle eviction, metrics,
// watch, and a graceful SIGTERM in the middle of a stream.

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <signal.h>

#include <algorithm>
#include <memory>
#include <optional>
#include <regex>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "process_util.h"
#include "sample_session.h"
#include "test_support.h"
#include "vo/client/sequence_input.h"
#include "vo/client/stream_client.h"
#include "vo/client/vo_service_client.h"
// Last: httplib pulls in <resolv.h>, whose `_res` macro breaks Eigen headers.
#include <httplib.h>

namespace vo::e2e {
namespace {

using ::testing::HasSubstr;
using vo::client::ChannelOptions;
using vo::client::VoServiceClient;

std::unique_ptr<VoServiceClient> Connect(const ServerProcess& server) {
  ChannelOptions options;
  options.target = server.address();
  return VoServiceClient::Connect(options);
}

std::string Metrics(const ServerProcess& server) {
  httplib::Client http("127.0.0.1", server.metrics_port());
  httplib::Result result = http.Get("/metrics");
  EXPECT_TRUE(result);
  return result ? result->body : std::string();
}

TEST(ServerLifecycle, SigtermDuringAStreamAnswersFramesInFlightAndExitsZero) {
  const std::string dir = vo::testing::MakeTempDir("e2e");
  ServerProcess server(dir, {"--max_frames_in_flight=4", "--shutdown_grace_s=20"});
  ASSERT_GT(server.port(), 0);
  std::unique_ptr<VoServiceClient> client = Connect(server);
  ChildProcess stream(
      {VO_CLIENT_BINARY, "stream", "--server=" + server.address(), "--sequence=" + Sample(),
       "--rate_hz=8", "--max_reconnects=0", "--keep_session", "--json"},
      dir + "/stream.stdout", dir + "/stream.stderr");
  // Mid-stream: some frames processed, more to come.
  ASSERT_TRUE(PollUntil(
      [&] {
        absl::StatusOr<std::vector<vo::v1::SessionInfo>> s = client->ListSessions();
        return s.ok() && !s->empty() && s->front().frames_processed() >= 5;
      },
      absl::Seconds(60)));
  server.process().Signal(SIGTERM);
  const std::optional<int> code = server.process().WaitFor(absl::Seconds(30));
  ASSERT_TRUE(code.has_value()) << "vo_server did not exit after SIGTERM";
  EXPECT_EQ(*code, 0);
  const std::string log = server.Log();
  EXPECT_THAT(log, HasSubstr("received SIGTERM"));
  EXPECT_THAT(log, HasSubstr("shutdown complete"));
  // Every frame the server had read was answered before the stream ended.
  std::smatch match;
  ASSERT_TRUE(std::regex_search(
      log, match, std::regex(R"(ends \(UNAVAILABLE: [^)]*\): (\d+) frames read, (\d+) answered)")))
      << log;
  EXPECT_EQ(match[1].str(), match[2].str());
  EXPECT_GE(std::stoi(match[1].str()), 5);
  EXPECT_LT(std::stoi(match[1].str()), 30);

  // The client saw the stream end and, with no reconnects allowed, failed.
  const std::optional<int> client_code = stream.WaitFor(absl::Seconds(60));
  ASSERT_TRUE(client_code.has_value());
  EXPECT_EQ(*client_code, 1);
  EXPECT_THAT(stream.Stderr(), HasSubstr("error"));

  const CommandResult health =
      RunCommand({VO_CLIENT_BINARY, "health", "--server=" + server.address(), "--rpc_timeout_s=2"},
                 dir, "health");
  EXPECT_EQ(health.exit_code, 1);
}

TEST(ServerLifecycle, LimitsAndUnknownSessionsOverTcp) {
  const std::string dir = vo::testing::MakeTempDir("e2e");
  ServerProcess server(dir, {"--max_sessions=1", "--max_message_bytes=300000"});
  ASSERT_GT(server.port(), 0);
  std::unique_ptr<VoServiceClient> client = Connect(server);
  absl::StatusOr<vo::client::CreatedSession> first = client->CreateSession(SampleSpec("lifecycle"));
  ASSERT_TRUE(first.ok()) << first.status();
  EXPECT_EQ(first->limits.max_message_bytes(), 300000u);
  EXPECT_EQ(client->CreateSession(SampleSpec("lifecycle")).status().code(),
            absl::StatusCode::kResourceExhausted);

  // Raw frames (2 x 466616 bytes) exceed the message limit: gRPC refuses
  // the message and ends the stream; the session survives.
  vo::client::SequenceInputOptions input_options;
  input_options.dir = Sample();
  absl::StatusOr<vo::client::SequenceInput> input = vo::client::SequenceInput::Open(input_options);
  ASSERT_TRUE(input.ok());
  std::unique_ptr<vo::client::FrameSource> raw =
      vo::client::MakeSequenceFrameSource(&*input, vo::client::FrameEncoding::kRaw);
  absl::StatusOr<vo::client::StreamResult> refused =
      vo::client::StreamFrames(*client, first->id, *raw, vo::client::StreamOptions());
  EXPECT_EQ(refused.status().code(), absl::StatusCode::kResourceExhausted) << refused.status();
  absl::StatusOr<std::vector<vo::v1::SessionInfo>> sessions = client->ListSessions();
  ASSERT_TRUE(sessions.ok());
  ASSERT_EQ(sessions->size(), 1u);
  EXPECT_EQ(sessions->front().session_id(), first->id);
  EXPECT_EQ(sessions->front().frames_processed(), 0u);

  const CommandResult watch = RunCommand({VO_CLIENT_BINARY, "watch", "--server=" + server.address(),
                                          "--session=" + std::string(32, 'f')},
                                         dir, "watch");
  EXPECT_EQ(watch.exit_code, 1);
  EXPECT_THAT(watch.err, HasSubstr("unknown session id"));
}

TEST(ServerLifecycle, IdleSessionIsEvictedAndCounted) {
  const std::string dir = vo::testing::MakeTempDir("e2e");
  ServerProcess server(dir, {"--session_idle_timeout_s=1", "--metrics_listen=127.0.0.1:0"});
  ASSERT_GT(server.port(), 0);
  ASSERT_GT(server.metrics_port(), 0);
  std::unique_ptr<VoServiceClient> client = Connect(server);
  const absl::Time created = absl::Now();
  absl::StatusOr<vo::client::CreatedSession> session =
      client->CreateSession(SampleSpec("lifecycle"));
  ASSERT_TRUE(session.ok()) << session.status();
  EXPECT_THAT(Metrics(server), HasSubstr("vo_sessions_active 1\n"));
  ASSERT_TRUE(PollUntil(
      [&] {
        absl::StatusOr<std::vector<vo::v1::SessionInfo>> s = client->ListSessions();
        return s.ok() && s->empty();
      },
      absl::Seconds(20)));
  EXPECT_GE(absl::Now() - created, absl::Seconds(1));
  const std::string metrics = Metrics(server);
  EXPECT_THAT(metrics, HasSubstr("vo_sessions_ended_total{reason=\"evicted\"} 1\n"));
  EXPECT_THAT(metrics, HasSubstr("vo_sessions_active 0\n"));
  EXPECT_EQ(client->GetTrajectory(session->id).status().code(), absl::StatusCode::kNotFound);
}

TEST(ServerLifecycle, WatcherAndMetricsFollowAStream) {
  const std::string dir = vo::testing::MakeTempDir("e2e");
  ServerProcess server(dir, {"--metrics_listen=127.0.0.1:0"});
  ASSERT_GT(server.port(), 0);
  std::unique_ptr<VoServiceClient> client = Connect(server);
  ChildProcess stream(
      {VO_CLIENT_BINARY, "stream", "--server=" + server.address(), "--sequence=" + Sample(),
       "--rate_hz=10", "--keep_session", "--label=watched", "--json"},
      dir + "/stream.stdout", dir + "/stream.stderr");
  std::string id;
  ASSERT_TRUE(PollUntil(
      [&] {
        absl::StatusOr<std::vector<vo::v1::SessionInfo>> s = client->ListSessions();
        if (!s.ok() || s->empty() || s->front().frames_processed() < 3) return false;
        id = s->front().session_id();
        return true;
      },
      absl::Seconds(60)));
  // Started mid-sequence: every later pose, in order, until the session closes.
  ChildProcess watch(
      {VO_CLIENT_BINARY, "watch", "--server=" + server.address(), "--session=" + id,
       "--output=" + dir + "/watched.txt", "--stats=" + dir + "/watched.csv", "--json"},
      dir + "/watch.stdout", dir + "/watch.stderr");
  const std::optional<int> stream_code = stream.WaitFor(absl::Seconds(120));
  ASSERT_TRUE(stream_code.has_value());
  ASSERT_EQ(*stream_code, 0) << stream.Stderr();
  ASSERT_TRUE(client->CloseSession(id).ok());
  const std::optional<int> watch_code = watch.WaitFor(absl::Seconds(30));
  ASSERT_TRUE(watch_code.has_value());
  ASSERT_EQ(*watch_code, 0) << watch.Stderr();

  const std::string summary = LastLine(watch.Stdout());
  const int first = static_cast<int>(JsonNumberField(summary, "first_frame").value_or(-1));
  EXPECT_GE(first, 3);
  EXPECT_EQ(JsonNumberField(summary, "last_frame"), 29);
  EXPECT_EQ(JsonNumberField(summary, "frames"), 30 - first);
  std::vector<std::string> lines = absl::StrSplit(watch.Stdout(), '\n', absl::SkipEmpty());
  ASSERT_EQ(static_cast<int>(lines.size()), 30 - first + 1);
  for (int k = 0; k + 1 < static_cast<int>(lines.size()); ++k) {
    EXPECT_EQ(JsonNumberField(lines[k], "frame"), first + k) << lines[k];
  }
  // The same poses in the files: one line each, and a stats row each after
  // the header, starting at the first watched frame.
  const std::string poses = ReadWholeFile(dir + "/watched.txt");
  EXPECT_EQ(std::count(poses.begin(), poses.end(), '\n'), 30 - first);
  const std::vector<std::string> rows =
      absl::StrSplit(ReadWholeFile(dir + "/watched.csv"), '\n', absl::SkipEmpty());
  ASSERT_EQ(static_cast<int>(rows.size()), 30 - first + 1);
  EXPECT_EQ(rows[0].substr(0, 19), "frame,timestamp_ns,");
  EXPECT_EQ(rows[1].substr(0, rows[1].find(',')), std::to_string(first));
  EXPECT_EQ(rows.back().substr(0, 3), "29,");

  const std::string metrics = Metrics(server);
  std::smatch match;
  ASSERT_TRUE(std::regex_search(
      metrics, match, std::regex(R"(vo_frames_processed_total\{state="tracking"\} (\d+))")));
  std::smatch init;
  ASSERT_TRUE(std::regex_search(
      metrics, init, std::regex(R"(vo_frames_processed_total\{state="initializing"\} (\d+))")));
  std::smatch lost;
  ASSERT_TRUE(std::regex_search(metrics, lost,
                                std::regex(R"(vo_frames_processed_total\{state="lost"\} (\d+))")));
  EXPECT_EQ(std::stoi(match[1]) + std::stoi(init[1]) + std::stoi(lost[1]), 30);
  EXPECT_THAT(metrics, HasSubstr("vo_stage_duration_seconds_count{stage=\"track\"} 30\n"));
  EXPECT_THAT(metrics, HasSubstr("vo_sessions_ended_total{reason=\"closed\"} 1\n"));
}

// A watcher whose server dies mid-session exits non-zero and still writes
// the poses it received.
TEST(ServerLifecycle, WatchThatLosesItsServerKeepsThePosesItGot) {
  const std::string dir = vo::testing::MakeTempDir("e2e");
  ServerProcess server(dir, {});
  ASSERT_GT(server.port(), 0);
  std::unique_ptr<VoServiceClient> client = Connect(server);
  // Paced at 2 Hz (15 s for the 30 frames), so that even on a loaded machine
  // the server is killed with frames still to come.
  ChildProcess stream(
      {VO_CLIENT_BINARY, "stream", "--server=" + server.address(), "--sequence=" + Sample(),
       "--rate_hz=2", "--keep_session", "--max_reconnects=0"},
      dir + "/stream.stdout", dir + "/stream.stderr");
  std::string id;
  ASSERT_TRUE(PollUntil(
      [&] {
        absl::StatusOr<std::vector<vo::v1::SessionInfo>> s = client->ListSessions();
        if (!s.ok() || s->empty()) return false;
        id = s->front().session_id();
        return true;
      },
      absl::Seconds(60)));
  ChildProcess watch({VO_CLIENT_BINARY, "watch", "--server=" + server.address(), "--session=" + id,
                      "--from_frame=0", "--output=" + dir + "/watched.txt", "--json"},
                     dir + "/watch.stdout", dir + "/watch.stderr");
  auto watched = [&] {
    const std::string out = watch.Stdout();
    return static_cast<int>(std::count(out.begin(), out.end(), '\n'));
  };
  ASSERT_TRUE(PollUntil([&] { return watched() >= 5; }, absl::Seconds(60))) << watch.Stderr();
  ASSERT_FALSE(stream.WaitFor(absl::ZeroDuration()).has_value())
      << "the stream ended before the kill:\n"
      << stream.Stderr();
  server.process().Signal(SIGKILL);
  const std::optional<int> code = watch.WaitFor(absl::Seconds(30));
  ASSERT_TRUE(code.has_value());
  EXPECT_EQ(*code, 1);
  const int received = watched();
  EXPECT_GE(received, 5);
  EXPECT_LT(received, 30);
  EXPECT_THAT(watch.Stderr(), HasSubstr(absl::StrCat("the ", received, " poses received are in")));
  const std::string poses = ReadWholeFile(dir + "/watched.txt");
  EXPECT_EQ(std::count(poses.begin(), poses.end(), '\n'), received);
  stream.Signal(SIGKILL);
  stream.WaitFor(absl::Seconds(10));
}

}  // namespace
}  // namespace vo::e2e
