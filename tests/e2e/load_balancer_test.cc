// Three vo_server replicas sharing one --checkpoint_dir behind HAProxy with
// the shipped config: sessions spread over the replicas and stick to them,
// every frame is processed exactly once, and a replica killed mid-stream
// loses no session (another adopts it from the checkpoints).

#include <gtest/gtest.h>
#include <signal.h>

#include <cstdlib>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "absl/time/clock.h"
#include "haproxy_util.h"
#include "process_util.h"
#include "test_support.h"

// After Eigen (test_support.h): httplib pulls in <resolv.h>, whose `_res`
// macro breaks Eigen's parameters of that name.
#include "httplib.h"

namespace vo::e2e {
namespace {

constexpr int kRobots = 12;
constexpr int kFrames = 16;
constexpr int kReplicas = 3;

#define VO_REQUIRE_HAPROXY()                                                        \
  if (!HaveHaproxy()) {                                                             \
    if (std::getenv("CI") != nullptr) FAIL() << "CI is set and haproxy is missing"; \
    GTEST_SKIP() << "no " << kHaproxy << " (apt-get install -y haproxy)";           \
  }

struct SessionRow {
  int replica = -1;
  int processed = 0;
  int replayed = 0;
  int last_frame = -1;
};

// Sessions of every live replica by label; `live[r]` false skips replica r.
std::map<std::string, std::vector<SessionRow>> SessionsByLabel(
    const std::vector<std::string>& addresses, const std::vector<bool>& live,
    const std::string& dir) {
  std::map<std::string, std::vector<SessionRow>> out;
  for (int r = 0; r < static_cast<int>(addresses.size()); ++r) {
    if (!live[r]) continue;
    const CommandResult list =
        RunCommand({VO_CLIENT_BINARY, "sessions", "--server=" + addresses[r], "--json"}, dir,
                   absl::StrCat("sessions", r), absl::Seconds(30));
    EXPECT_EQ(list.exit_code, 0) << list.err;
    for (absl::string_view line : absl::StrSplit(list.out, '\n', absl::SkipEmpty())) {
      const std::string row(line);
      const std::string label = JsonStringField(row, "label");
      if (label.empty()) continue;
      SessionRow s;
      s.replica = r;
      s.processed = static_cast<int>(JsonNumberField(row, "frames_processed").value_or(-1));
      s.replayed = static_cast<int>(JsonNumberField(row, "frames_replayed").value_or(-1));
      s.last_frame = static_cast<int>(JsonNumberField(row, "last_frame_index").value_or(-1));
      out[label].push_back(s);
    }
  }
  return out;
}

class LoadBalancer : public ::testing::Test {
 protected:
  void SetUp() override {
    VO_REQUIRE_HAPROXY();
    dir_ = vo::testing::MakeTempDir("e2e_lb");
    const std::string drive = dir_ + "/drive";
    const CommandResult synth =
        RunCommand({VO_CLIENT_BINARY, "synth", "--output=" + drive,
                    absl::StrCat("--frames=", kFrames + kRobots - 1), "--seed=24"},
                   dir_, "synth");
    ASSERT_EQ(synth.exit_code, 0) << synth.err;
    for (int i = 0; i < kRobots; ++i) {
      const std::string sequence = absl::StrCat(dir_, "/robot_", i);
      MakeSubsequence(drive, i, kFrames, sequence);
      const std::string output = absl::StrCat(dir_, "/reference_", i, ".txt");
      const CommandResult run =
          RunCommand({VO_CLIENT_BINARY, "run", "--sequence=" + sequence, "--output=" + output},
                     dir_, absl::StrCat("run_", i));
      ASSERT_EQ(run.exit_code, 0) << run.err;
      reference_.push_back(ReadWholeFile(output));
    }
    for (int r = 0; r < kReplicas; ++r) {
      servers_.push_back(std::make_unique<ServerProcess>(
          dir_,
          std::vector<std::string>{
              "--workers=1", "--engine_threads=1", "--checkpoint_dir=" + dir_ + "/checkpoints",
              absl::StrCat("--replica_id=replica", r), "--metrics_listen=127.0.0.1:0"},
          absl::StrCat("server", r)));
      ASSERT_GT(servers_.back()->port(), 0);
      addresses_.push_back(servers_.back()->address());
    }
    proxy_ = std::make_unique<HaproxyProcess>(dir_, addresses_);
    // Up once a call through it reaches a replica.
    const bool up = PollUntil(
        [&] {
          return RunCommand({VO_CLIENT_BINARY, "health", "--server=" + proxy_->address(),
                             "--rpc_timeout_s=1"},
                            dir_, "health", absl::Seconds(5))
                     .exit_code == 0;
        },
        absl::Seconds(20));
    ASSERT_TRUE(up) << ReadWholeFile(dir_ + "/haproxy.log");
  }

  virtual int LeaseTtlSeconds() const { return 2; }

  // Waits until replica `r` runs at least two sessions past their first
  // frames, so that stopping it lands mid-stream.
  bool WaitUntilBusy(int r) {
    std::vector<bool> only(kReplicas, false);
    only[r] = true;
    return PollUntil(
        [&] {
          int started = 0;
          for (const auto& [label, rows] : SessionsByLabel(addresses_, only, dir_)) {
            started += rows[0].processed >= 3 ? 1 : 0;
          }
          return started >= 2;
        },
        absl::Seconds(120));
  }

  std::unique_ptr<ChildProcess> StartRobot(int i, double rate_hz) {
    return std::make_unique<ChildProcess>(
        std::vector<std::string>{VO_CLIENT_BINARY, "stream", "--server=" + proxy_->address(),
                                 absl::StrCat("--sequence=", dir_, "/robot_", i),
                                 absl::StrCat("--output=", dir_, "/robot_", i, ".txt"),
                                 absl::StrCat("--label=robot_", i), "--keep_session",
                                 absl::StrCat("--rate_hz=", rate_hz), "--max_reconnects=20",
                                 "--json"},
        absl::StrCat(dir_, "/robot_", i, ".stdout"), absl::StrCat(dir_, "/robot_", i, ".stderr"));
  }

  // Every robot exited 0 with the in-process poses byte for byte.
  void ExpectEveryRobotComplete(std::vector<std::unique_ptr<ChildProcess>>& robots) {
    for (int i = 0; i < kRobots; ++i) {
      SCOPED_TRACE(absl::StrCat("robot_", i));
      const std::optional<int> code = robots[i]->WaitFor(absl::Seconds(300));
      ASSERT_TRUE(code.has_value());
      EXPECT_EQ(*code, 0) << robots[i]->Stderr();
      EXPECT_EQ(ReadWholeFile(absl::StrCat(dir_, "/robot_", i, ".txt")), reference_[i]);
    }
  }

  std::string dir_;
  std::vector<std::string> reference_;
  std::vector<std::unique_ptr<ServerProcess>> servers_;
  std::vector<std::string> addresses_;
  std::unique_ptr<HaproxyProcess> proxy_;
};

TEST_F(LoadBalancer, SessionsSpreadStickAndEveryFrameIsProcessedOnce) {
  std::vector<std::unique_ptr<ChildProcess>> robots;
  for (int i = 0; i < kRobots; ++i) robots.push_back(StartRobot(i, 0.0));
  ExpectEveryRobotComplete(robots);
  // Stuck from the first Track call: a stream sent to the wrong replica
  // would have been refused and retried.
  for (int i = 0; i < kRobots; ++i) {
    const std::string summary = LastLine(robots[i]->Stdout());
    EXPECT_EQ(JsonNumberField(summary, "reconnects"), 0) << "robot_" << i << ": " << summary;
    EXPECT_EQ(JsonNumberField(summary, "replayed_frames"), 0) << "robot_" << i;
  }

  const auto sessions = SessionsByLabel(addresses_, {true, true, true}, dir_);
  ASSERT_EQ(sessions.size(), static_cast<size_t>(kRobots));
  std::vector<int> per_replica(kReplicas, 0);
  for (const auto& [label, rows] : sessions) {
    SCOPED_TRACE(label);
    ASSERT_EQ(rows.size(), 1u) << "a session on two replicas";
    EXPECT_EQ(rows[0].processed, kFrames);
    EXPECT_EQ(rows[0].replayed, 0);
    EXPECT_EQ(rows[0].last_frame, kFrames - 1);
    ++per_replica[rows[0].replica];
  }
  for (int r = 0; r < kReplicas; ++r) {
    EXPECT_GE(per_replica[r], 2) << "replica " << r;
    EXPECT_LE(per_replica[r], 6) << "replica " << r;
  }
}

TEST_F(LoadBalancer, NoRobotLosesItsSessionWhenAReplicaIsKilledMidStream) {
  // Paced so a sequence lasts ~2 s and the kill lands mid-stream.
  std::vector<std::unique_ptr<ChildProcess>> robots;
  for (int i = 0; i < kRobots; ++i) robots.push_back(StartRobot(i, 8.0));
  const int victim = 1;
  ASSERT_TRUE(WaitUntilBusy(victim));
  servers_[victim]->process().Signal(SIGKILL);
  ASSERT_TRUE(servers_[victim]->process().WaitFor(absl::Seconds(10)).has_value());
  ExpectEveryRobotComplete(robots);
  int reconnected = 0;
  for (int i = 0; i < kRobots; ++i) {
    reconnected += JsonNumberField(LastLine(robots[i]->Stdout()), "reconnects").value_or(0) > 0;
  }
  EXPECT_GE(reconnected, 2) << "the victim's robots did not move";

  const auto sessions = SessionsByLabel(addresses_, {true, false, true}, dir_);
  ASSERT_EQ(sessions.size(), static_cast<size_t>(kRobots));
  for (const auto& [label, rows] : sessions) {
    SCOPED_TRACE(label);
    ASSERT_EQ(rows.size(), 1u) << "a session on two replicas";
    EXPECT_EQ(rows[0].last_frame, kFrames - 1);
  }
  int adopted = 0;
  for (int r : {0, 2}) {
    const std::string log = servers_[r]->Log();
    for (size_t at = log.find("adopted from its checkpoint"); at != std::string::npos;
         at = log.find("adopted from its checkpoint", at + 1)) {
      ++adopted;
    }
    httplib::Client http("127.0.0.1", servers_[r]->metrics_port());
    const httplib::Result metrics = http.Get("/metrics");
    ASSERT_TRUE(metrics) << "no /metrics on replica " << r;
    const size_t at = metrics->body.find("\nvo_sessions_adopted_total ");
    ASSERT_NE(at, std::string::npos);
    adopted -= std::atoi(metrics->body.c_str() + at + 27);
  }
  // Log lines and counters agree, and the victim had sessions to give.
  EXPECT_EQ(adopted, 0);
  const auto metrics_of = [&](int r) {
    httplib::Client http("127.0.0.1", servers_[r]->metrics_port());
    const httplib::Result m = http.Get("/metrics");
    const size_t at = m ? m->body.find("\nvo_sessions_adopted_total ") : std::string::npos;
    return at == std::string::npos ? 0 : std::atoi(m->body.c_str() + at + 27);
  };
  EXPECT_GE(metrics_of(0) + metrics_of(2), 2);
}

// Leases far longer than the test: only a released lease lets a session
// move in time.
class LoadBalancerLongLeases : public LoadBalancer {
 protected:
  int LeaseTtlSeconds() const override { return 120; }
};

TEST_F(LoadBalancerLongLeases, DrainedReplicaReleasesItsSessionsAtOnce) {
  std::vector<std::unique_ptr<ChildProcess>> robots;
  for (int i = 0; i < kRobots; ++i) robots.push_back(StartRobot(i, 8.0));
  const int victim = 1;
  ASSERT_TRUE(WaitUntilBusy(victim));
  const absl::Time drained = absl::Now();
  servers_[victim]->process().Signal(SIGTERM);
  EXPECT_EQ(servers_[victim]->process().WaitFor(absl::Seconds(30)), 0) << servers_[victim]->Log();
  EXPECT_NE(servers_[victim]->Log().find("released"), std::string::npos);
  ExpectEveryRobotComplete(robots);
  EXPECT_LT(absl::Now() - drained, absl::Seconds(60)) << "sessions waited for their leases";
  int adopted = 0;
  for (int r : {0, 2}) {
    const std::string log = servers_[r]->Log();
    for (size_t at = log.find("adopted from its checkpoint"); at != std::string::npos;
         at = log.find("adopted from its checkpoint", at + 1)) {
      ++adopted;
    }
  }
  EXPECT_GE(adopted, 2);
}

}  // namespace
}  // namespace vo::e2e
