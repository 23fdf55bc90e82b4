#include "session_lease.h"

#include <gtest/gtest.h>

#include <atomic>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/str_cat.h"
#include "test_support.h"

namespace vo::server {
namespace {

// A clock the test moves by hand, shared by every replica of one test.
struct FakeClock {
  std::mutex mu;
  absl::Time now = absl::FromUnixSeconds(1'800'000'000);
  absl::Time Get() {
    std::lock_guard<std::mutex> lock(mu);
    return now;
  }
  void Advance(absl::Duration d) {
    std::lock_guard<std::mutex> lock(mu);
    now += d;
  }
};

SessionLeasesOptions Replica(const std::string& owner, FakeClock* clock) {
  SessionLeasesOptions options;
  options.owner = owner;
  options.ttl = absl::Seconds(2);
  options.clock = [clock] { return clock->Get(); };
  return options;
}

std::string SessionDir(const std::string& tag) {
  const std::string dir = vo::testing::MakeTempDir(tag) + "/s";
  std::filesystem::create_directories(dir);
  return dir;
}

TEST(SessionLease, EncodesAndDecodesOneLine) {
  const LeaseRecord lease{"replica-a", absl::FromUnixMillis(1234567)};
  EXPECT_EQ(EncodeLease(lease), "vo-lease 1 replica-a 1234567\n");
  absl::StatusOr<LeaseRecord> back = DecodeLease(EncodeLease(lease), "x");
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->owner, "replica-a");
  EXPECT_EQ(back->expiry, lease.expiry);
}

TEST(SessionLease, LiveLeaseIsRespectedWhileItsOwnerRenews) {
  FakeClock clock;
  const std::string dir = SessionDir("lease_live");
  SessionLeases a(Replica("a", &clock));
  SessionLeases b(Replica("b", &clock));
  ASSERT_TRUE(a.Acquire("s", dir).ok());
  EXPECT_TRUE(a.Holds("s"));
  // Ten renewals at a quarter of the ttl: b never gets in, however long.
  for (int i = 0; i < 10; ++i) {
    clock.Advance(absl::Milliseconds(500));
    EXPECT_TRUE(a.RenewAll().empty());
    const absl::Status taken = b.Acquire("s", dir);
    EXPECT_TRUE(absl::IsUnavailable(taken)) << taken;
    EXPECT_NE(taken.message().find("leased to replica a"), absl::string_view::npos) << taken;
  }
  EXPECT_TRUE(a.Holds("s"));
  EXPECT_EQ(b.num_held(), 0);
}

TEST(SessionLease, StaleLeaseIsTakenOverAfterItsExpiryAndTheOldOwnerStops) {
  FakeClock clock;
  const std::string dir = SessionDir("lease_stale");
  SessionLeases a(Replica("a", &clock));
  SessionLeases b(Replica("b", &clock));
  ASSERT_TRUE(a.Acquire("s", dir).ok());
  // a stops renewing (killed or stalled). Just before the expiry: still a's.
  clock.Advance(absl::Milliseconds(1999));
  EXPECT_TRUE(absl::IsUnavailable(b.Acquire("s", dir)));
  // a no longer writes in the last quarter of its lease, before b may start.
  EXPECT_FALSE(a.Holds("s"));
  clock.Advance(absl::Milliseconds(2));
  ASSERT_TRUE(b.Acquire("s", dir).ok());
  EXPECT_TRUE(b.Holds("s"));
  EXPECT_EQ(LatestLeaseGeneration(dir), 2);
  // a wakes up: its renewal finds the later generation and gives up.
  std::vector<std::string> lost = a.RenewAll();
  ASSERT_EQ(lost.size(), 1u);
  EXPECT_EQ(lost[0], "s");
  EXPECT_FALSE(a.Holds("s"));
}

TEST(SessionLease, ReleasedLeaseIsTakenAtOnce) {
  FakeClock clock;
  const std::string dir = SessionDir("lease_release");
  SessionLeases a(Replica("a", &clock));
  SessionLeases b(Replica("b", &clock));
  ASSERT_TRUE(a.Acquire("s", dir).ok());
  a.Release("s");
  EXPECT_FALSE(a.Holds("s"));
  EXPECT_TRUE(b.Acquire("s", dir).ok());
}

TEST(SessionLease, CorruptLeaseFileIsAClearError) {
  FakeClock clock;
  const std::string dir = SessionDir("lease_corrupt");
  std::ofstream(LeasePath(dir, 3)) << "\x01garbage";
  SessionLeases a(Replica("a", &clock));
  const absl::Status status = a.Acquire("s", dir);
  EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss) << status;
  EXPECT_NE(status.message().find(LeasePath(dir, 3)), absl::string_view::npos) << status;
  EXPECT_NE(status.message().find("corrupt"), absl::string_view::npos) << status;
  EXPECT_EQ(a.num_held(), 0);
}

// Many replicas race for one expired lease, each from its own thread: exactly
// one ends up holding it, every round.
TEST(SessionLease, RacingAdoptionsLeaveExactlyOneOwner) {
  FakeClock clock;
  constexpr int kReplicas = 8;
  for (int round = 0; round < 20; ++round) {
    const std::string dir = SessionDir(absl::StrCat("lease_race_", round));
    {
      SessionLeases dead(Replica("dead", &clock));
      ASSERT_TRUE(dead.Acquire("s", dir).ok());
    }
    clock.Advance(absl::Seconds(3));
    std::vector<std::unique_ptr<SessionLeases>> replicas;
    for (int r = 0; r < kReplicas; ++r) {
      replicas.push_back(std::make_unique<SessionLeases>(Replica(absl::StrCat("r", r), &clock)));
    }
    std::atomic<int> go{0};
    std::atomic<int> won{0};
    std::vector<std::thread> threads;
    for (int r = 0; r < kReplicas; ++r) {
      threads.emplace_back([&, r] {
        go.fetch_add(1);
        while (go.load() < kReplicas) {
        }
        if (replicas[r]->Acquire("s", dir).ok()) won.fetch_add(1);
      });
    }
    for (std::thread& t : threads) t.join();
    EXPECT_EQ(won.load(), 1) << "round " << round;
    int holders = 0;
    for (const auto& r : replicas) holders += r->Holds("s") ? 1 : 0;
    EXPECT_EQ(holders, 1) << "round " << round;
  }
}

}  // namespace
}  // namespace vo::server
