// A thousand sessions created and never closed: the limit holds, each
// session costs little memory, and idle eviction gives every slot (and most
// of the memory) back.

#include <gmock/gmock.h>
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <chrono>
#include <cstdint>
#include <iostream>
#include <memory>
#include <optional>
#include <regex>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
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
using vo::client::VoServiceClient;

constexpr int kSessions = 1000;
// Far longer than creating the thousand takes (0.2-0.45 s in Release), so
// all of them are held at once before the first is evicted.
constexpr int kIdleTimeoutS = 5;

size_t NumSessions(VoServiceClient& client) {
  absl::StatusOr<std::vector<vo::v1::SessionInfo>> sessions = client.ListSessions();
  EXPECT_TRUE(sessions.ok()) << sessions.status();
  return sessions.ok() ? sessions->size() : 0;
}

std::string Metrics(const ServerProcess& server) {
  httplib::Client http("127.0.0.1", server.metrics_port());
  httplib::Result result = http.Get("/metrics");
  EXPECT_TRUE(result);
  return result ? result->body : std::string();
}

// The value of the sample whose name (and labels) match `name_regex`.
std::optional<int64_t> MetricValue(const std::string& metrics, const std::string& name_regex) {
  std::smatch match;
  if (!std::regex_search(metrics, match, std::regex("\n" + name_regex + " (\\d+)\n"))) {
    return std::nullopt;
  }
  return std::stoll(match[1].str());
}

TEST(AbandonedSessions, ThousandAreHeldThenEvictedAndTheServerStillTracks) {
  const std::string dir = vo::testing::MakeTempDir("e2e");
  ServerProcess server(dir, {absl::StrCat("--max_sessions=", kSessions),
                             absl::StrCat("--session_idle_timeout_s=", kIdleTimeoutS),
                             "--metrics_listen=127.0.0.1:0"});
  ASSERT_GT(server.port(), 0);
  ASSERT_GT(server.metrics_port(), 0);
  vo::client::ChannelOptions channel;
  channel.target = server.address();
  std::unique_ptr<VoServiceClient> client = VoServiceClient::Connect(channel);
  const vo::client::SessionSpec spec = SampleSpec("abandoned");
  ASSERT_EQ(NumSessions(*client), 0u);
  const int64_t baseline_kib = ResidentKib(server.process().pid());
  ASSERT_GT(baseline_kib, 0);

  const absl::Time first_created = absl::Now();
  for (int i = 0; i < kSessions; ++i) {
    absl::StatusOr<vo::client::CreatedSession> session = client->CreateSession(spec);
    ASSERT_TRUE(session.ok()) << "session " << i << ": " << session.status();
  }
  const absl::Duration create_time = absl::Now() - first_created;
  const absl::Status refused = client->CreateSession(spec).status();
  EXPECT_EQ(refused.code(), absl::StatusCode::kResourceExhausted) << refused;
  EXPECT_THAT(refused.message(), HasSubstr("--max_sessions"));
  const size_t held = NumSessions(*client);
  const int64_t full_kib = ResidentKib(server.process().pid());
  // Otherwise the first ones may already be gone.
  ASSERT_LT(absl::Now() - first_created, absl::Seconds(kIdleTimeoutS))
      << "creating " << kSessions << " sessions took longer than the idle timeout";
  EXPECT_EQ(held, static_cast<size_t>(kSessions));
  EXPECT_EQ(MetricValue(Metrics(server), "vo_sessions_active"), kSessions);

  // The registry drops the sessions first, then counts them in the metrics
  // one by one: wait for both (polling the small metrics page first).
  const absl::Time evict_start = absl::Now();
  ASSERT_TRUE(PollUntil(
      [&] {
        const std::string metrics = Metrics(server);
        return MetricValue(metrics, "vo_sessions_active") == 0 &&
               MetricValue(metrics, R"(vo_sessions_ended_total\{reason="evicted"\})") ==
                   kSessions &&
               NumSessions(*client) == 0;
      },
      absl::Seconds(kIdleTimeoutS + 30)))
      << "sessions left: " << NumSessions(*client);
  const absl::Duration evict_wait = absl::Now() - evict_start;
  // The registry forgets the sessions before it frees them and trims the
  // heap (malloc_trim): RSS follows within tens of milliseconds.
  const int64_t full_growth_kib = full_kib - baseline_kib;
  int64_t evicted_kib = 0;
  const bool returned = PollUntil(
      [&] {
        evicted_kib = ResidentKib(server.process().pid());
        return evicted_kib - baseline_kib < full_growth_kib / 4;
      },
      absl::Seconds(10));

  std::cout << absl::StrFormat(
      "abandoned sessions: %d created in %s; RSS %.1f MiB idle, %.1f MiB with %d sessions "
      "(%.1f KiB each), %.1f MiB after eviction (%s after the last was created)\n",
      kSessions, absl::FormatDuration(create_time), baseline_kib / 1024.0, full_kib / 1024.0,
      kSessions, static_cast<double>(full_kib - baseline_kib) / kSessions, evicted_kib / 1024.0,
      absl::FormatDuration(evict_wait));
  // Measured: 45 KiB per session (an engine allocates its image buffers on
  // its first frame), and RSS back within 2-10 MiB of idle after eviction.
  EXPECT_LT(full_growth_kib, kSessions * 100);
  EXPECT_TRUE(returned) << "RSS " << evicted_kib << " KiB after eviction, " << baseline_kib
                        << " KiB before the sessions, " << full_kib << " KiB with them";

  // Every slot is free again, and a new session tracks.
  absl::StatusOr<vo::client::CreatedSession> fresh = client->CreateSession(spec);
  ASSERT_TRUE(fresh.ok()) << fresh.status();
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(60));
  auto stream = client->stub()->Track(&context);
  for (int i = 0; i < 3; ++i) {
    vo::v1::Frame frame;
    frame.set_session_id(fresh->id);
    frame.set_frame_index(static_cast<uint64_t>(i));
    frame.set_timestamp_ns(i * int64_t{100'000'000});
    frame.mutable_left()->set_encoding(vo::v1::IMAGE_ENCODING_PNG);
    frame.mutable_left()->set_data(
        ReadWholeFile(absl::StrFormat("%s/image_0/%06d.png", Sample(), i)));
    frame.mutable_right()->set_encoding(vo::v1::IMAGE_ENCODING_PNG);
    frame.mutable_right()->set_data(
        ReadWholeFile(absl::StrFormat("%s/image_1/%06d.png", Sample(), i)));
    ASSERT_TRUE(stream->Write(frame));
    vo::v1::PoseUpdate update;
    ASSERT_TRUE(stream->Read(&update));
    EXPECT_EQ(update.frame_index(), static_cast<uint64_t>(i));
    EXPECT_FALSE(update.has_error()) << update.error().message();
  }
  stream->WritesDone();
  const grpc::Status status = stream->Finish();
  EXPECT_TRUE(status.ok()) << status.error_message();
  EXPECT_EQ(NumSessions(*client), 1u);
}

}  // namespace
}  // namespace vo::e2e
