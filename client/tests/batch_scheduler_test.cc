#include "vo/client/batch_scheduler.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <atomic>
#include <condition_variable>
#include <map>
#include <mutex>
#include <set>
#include <vector>

namespace vo::client {
namespace {

// Records every call, so tests can assert that each job finished exactly once.
struct Log {
  std::mutex mu;
  std::vector<std::pair<int, int>> attempts;  // (job, server)
  std::map<int, int> done;                    // job -> times done
  std::map<int, int> probes;                  // server -> probes
};

// Holds the first `n` callers until `n` are inside at once, so a test can
// make attempts overlap the way real (long) attempts do, without sleeping.
class Gate {
 public:
  explicit Gate(int n) : n_(n) {}
  void Pass() {
    std::unique_lock<std::mutex> lock(mu_);
    if (arrived_ >= n_) return;
    if (++arrived_ == n_) cv_.notify_all();
    cv_.wait(lock, [this] { return arrived_ >= n_; });
  }

 private:
  std::mutex mu_;
  std::condition_variable cv_;
  const int n_;
  int arrived_ = 0;
};

BatchSchedulerOptions FastOptions(int num_servers) {
  BatchSchedulerOptions options;
  options.num_servers = num_servers;
  options.server_retry_delay = absl::Milliseconds(20);
  options.no_server_timeout = absl::Milliseconds(300);
  return options;
}

TEST(BatchSchedulerOptions, DefaultsAreValid) {
  EXPECT_TRUE(BatchSchedulerOptions().Validate().ok());
}

TEST(BatchSchedulerOptions, RejectsBadFields) {
  BatchSchedulerOptions options;
  options.max_attempts = 0;
  EXPECT_EQ(options.Validate().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(options.Validate().message()), ::testing::HasSubstr("max_attempts"));
  options = BatchSchedulerOptions();
  options.num_servers = 0;
  EXPECT_EQ(options.Validate().code(), absl::StatusCode::kInvalidArgument);
}

TEST(RunBatch, EveryJobRunsOnceAndServersShareTheWork) {
  Log log;
  const int kJobs = 9;
  Gate first_three(3);
  std::vector<JobRecord> records = RunBatch(
      kJobs, FastOptions(3),
      [&](int job, int server, int) {
        first_three.Pass();
        std::lock_guard<std::mutex> lock(log.mu);
        log.attempts.emplace_back(job, server);
        ++log.done[job];
        return AttemptResult{AttemptOutcome::kDone, absl::OkStatus()};
      },
      [](int) { return true; });
  ASSERT_EQ(records.size(), static_cast<size_t>(kJobs));
  std::set<int> servers_used;
  for (int job = 0; job < kJobs; ++job) {
    EXPECT_TRUE(records[job].status.ok()) << job;
    EXPECT_EQ(records[job].attempts, 1);
    EXPECT_EQ(log.done[job], 1);
    servers_used.insert(records[job].server);
  }
  EXPECT_EQ(log.attempts.size(), static_cast<size_t>(kJobs));
  EXPECT_EQ(servers_used.size(), 3u);
}

TEST(RunBatch, JobOfAFailedServerMovesToAnotherServerAndFinishesOnce) {
  Log log;
  std::atomic<bool> server1_dead{false};
  // The first three attempts overlap, one per server, as long sequences
  // would; server 1 dies during its first one.
  Gate first_three(3);
  std::vector<JobRecord> records = RunBatch(
      6, FastOptions(3),
      [&](int job, int server, int) {
        first_three.Pass();
        {
          std::lock_guard<std::mutex> lock(log.mu);
          log.attempts.emplace_back(job, server);
        }
        // Server 1 dies during its first job and stays dead.
        if (server == 1) {
          server1_dead = true;
          return AttemptResult{AttemptOutcome::kServerFailed, absl::UnavailableError("reset")};
        }
        std::lock_guard<std::mutex> lock(log.mu);
        ++log.done[job];
        return AttemptResult{AttemptOutcome::kDone, absl::OkStatus()};
      },
      [&](int server) {
        std::lock_guard<std::mutex> lock(log.mu);
        ++log.probes[server];
        return !(server == 1 && server1_dead);
      });
  int moved = 0;
  for (int job = 0; job < 6; ++job) {
    SCOPED_TRACE(job);
    EXPECT_TRUE(records[job].status.ok()) << records[job].status;
    EXPECT_EQ(log.done[job], 1);
    EXPECT_NE(records[job].server, 1);
    if (records[job].attempts > 1) {
      ++moved;
      EXPECT_THAT(records[job].failed_servers, ::testing::ElementsAre(1));
    }
  }
  EXPECT_EQ(moved, 1);  // the one job server 1 had; it got no other
  EXPECT_GE(log.probes[1], 1);
}

TEST(RunBatch, JobFailureIsNotRetried) {
  std::atomic<int> calls{0};
  std::vector<JobRecord> records = RunBatch(
      2, FastOptions(2),
      [&](int job, int, int) {
        ++calls;
        if (job == 0) {
          return AttemptResult{AttemptOutcome::kJobFailed,
                               absl::InvalidArgumentError("corrupt image")};
        }
        return AttemptResult{AttemptOutcome::kDone, absl::OkStatus()};
      },
      [](int) { return true; });
  EXPECT_EQ(records[0].status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(records[0].attempts, 1);
  EXPECT_TRUE(records[1].status.ok());
  EXPECT_EQ(calls.load(), 2);
}

TEST(RunBatch, GivesUpAfterMaxAttempts) {
  BatchSchedulerOptions options = FastOptions(2);
  options.max_attempts = 2;
  std::vector<JobRecord> records = RunBatch(
      1, options,
      [](int, int, int) {
        return AttemptResult{AttemptOutcome::kServerFailed, absl::UnavailableError("down")};
      },
      [](int) { return true; });
  EXPECT_EQ(records[0].status.code(), absl::StatusCode::kUnavailable);
  EXPECT_THAT(std::string(records[0].status.message()), ::testing::HasSubstr("2 attempts"));
  EXPECT_EQ(records[0].attempts, 2);
  // The second attempt went to the server the job had not failed on.
  EXPECT_THAT(records[0].failed_servers, ::testing::ElementsAre(0, 1));
}

TEST(RunBatch, ServersThatNeverAnswerFailTheJobsAfterTheTimeout) {
  std::atomic<int> calls{0};
  std::vector<JobRecord> records = RunBatch(
      3, FastOptions(2),
      [&](int, int, int) {
        ++calls;
        return AttemptResult{AttemptOutcome::kDone, absl::OkStatus()};
      },
      [](int) { return false; });
  EXPECT_EQ(calls.load(), 0);
  for (const JobRecord& record : records) {
    EXPECT_EQ(record.status.code(), absl::StatusCode::kUnavailable);
    EXPECT_EQ(record.attempts, 0);
  }
}

TEST(RunBatch, AServerThatComesBackIsUsedAgain) {
  std::atomic<int> probes{0};
  std::vector<JobRecord> records = RunBatch(
      2, FastOptions(1),
      [](int, int, int) {
        return AttemptResult{AttemptOutcome::kDone, absl::OkStatus()};
      },
      [&](int) { return ++probes >= 3; });  // down for the first two probes
  for (const JobRecord& record : records) EXPECT_TRUE(record.status.ok()) << record.status;
  EXPECT_EQ(probes.load(), 3);
}

TEST(RunBatch, InvalidOptionsFailEveryJob) {
  BatchSchedulerOptions options;
  options.num_servers = 0;
  std::vector<JobRecord> records = RunBatch(
      2, options, [](int, int, int) { return AttemptResult{}; }, [](int) { return true; });
  ASSERT_EQ(records.size(), 2u);
  for (const JobRecord& record : records) {
    EXPECT_EQ(record.status.code(), absl::StatusCode::kInvalidArgument);
  }
}

}  // namespace
}  // namespace vo::client
