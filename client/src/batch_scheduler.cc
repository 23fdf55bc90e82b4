#include "vo/client/batch_scheduler.h"

#include <algorithm>
#include <chrono>
#include <condition_variable>
#include <deque>
#include <mutex>
#include <optional>
#include <thread>
#include <vector>

#include "absl/strings/str_cat.h"

namespace vo::client {
namespace {

using Clock = std::chrono::steady_clock;

enum class ServerState {
  kUnknown,  // not probed yet
  kUsable,
  kResting,  // failed; probe again at retry_at
};

struct Server {
  ServerState state = ServerState::kUnknown;
  Clock::time_point retry_at;
  bool probing = false;
  int running = 0;
};

// All mutable state of one RunBatch call, guarded by `mu`. Worker threads
// take a job and a server under the lock, release it for the attempt or the
// probe, and report back under the lock.
class Batch {
 public:
  Batch(int num_jobs, const BatchSchedulerOptions& options, const RunAttemptFn& run,
        const ProbeServerFn& probe)
      : options_(options),
        run_(run),
        probe_(probe),
        servers_(options.num_servers),
        records_(num_jobs),
        last_usable_(Clock::now()) {
    for (int job = 0; job < num_jobs; ++job) pending_.push_back(job);
  }

  std::vector<JobRecord> Run() {
    const int parallel = options_.parallel > 0 ? options_.parallel : options_.num_servers;
    const int num_workers = std::max(1, std::min<int>(parallel, records_.size()));
    std::vector<std::thread> workers;
    for (int i = 0; i < num_workers; ++i) workers.emplace_back([this] { Work(); });
    for (std::thread& worker : workers) worker.join();
    return std::move(records_);
  }

 private:
  void Work() {
    std::unique_lock<std::mutex> lock(mu_);
    for (;;) {
      if (pending_.empty()) {
        if (running_ == 0) {
          cv_.notify_all();
          return;
        }
        cv_.wait(lock);  // a running attempt may put its job back
        continue;
      }
      const int job = pending_.front();
      const std::optional<int> server = PickServer(job);
      // Before stacking a second attempt on a busy server, find out whether
      // a server not yet probed (or back from rest) can take it.
      if (!server.has_value() || servers_[*server].running > 0) {
        if (std::optional<int> due = ServerDueForProbe()) {
          Probe(*due, lock);
          continue;
        }
      }
      if (server.has_value()) {
        pending_.pop_front();
        RunAttempt(job, *server, lock);
        continue;
      }
      // No server can take work now.
      const auto now = Clock::now();
      if (running_ == 0 && !AnyProbing() &&
          now - last_usable_ >= absl::ToChronoNanoseconds(options_.no_server_timeout)) {
        FailPending(absl::UnavailableError(absl::StrCat(
            "no server was usable for ", absl::FormatDuration(options_.no_server_timeout))));
        continue;
      }
      std::optional<Clock::time_point> wake = NextRetry();
      const auto timeout_at = last_usable_ + absl::ToChronoNanoseconds(options_.no_server_timeout);
      if (!wake.has_value() || *wake > timeout_at) wake = timeout_at;
      cv_.wait_until(lock, *wake);
    }
  }

  // The usable server with the fewest running attempts, preferring servers
  // this job has not failed on.
  std::optional<int> PickServer(int job) const {
    const std::vector<int>& failed = records_[job].failed_servers;
    std::optional<int> best;
    auto key = [&](int s) {
      const bool failed_here = std::find(failed.begin(), failed.end(), s) != failed.end();
      return std::make_pair(failed_here ? 1 : 0, servers_[s].running);
    };
    for (int s = 0; s < static_cast<int>(servers_.size()); ++s) {
      if (servers_[s].state != ServerState::kUsable) continue;
      if (!best.has_value() || key(s) < key(*best)) best = s;
    }
    return best;
  }

  std::optional<int> ServerDueForProbe() const {
    const auto now = Clock::now();
    for (int s = 0; s < static_cast<int>(servers_.size()); ++s) {
      const Server& server = servers_[s];
      if (server.probing) continue;
      if (server.state == ServerState::kUnknown ||
          (server.state == ServerState::kResting && server.retry_at <= now)) {
        return s;
      }
    }
    return std::nullopt;
  }

  std::optional<Clock::time_point> NextRetry() const {
    std::optional<Clock::time_point> next;
    for (const Server& server : servers_) {
      if (server.state == ServerState::kResting && !server.probing &&
          (!next.has_value() || server.retry_at < *next)) {
        next = server.retry_at;
      }
    }
    return next;
  }

  bool AnyProbing() const {
    return std::any_of(servers_.begin(), servers_.end(), [](const Server& s) { return s.probing; });
  }

  void Probe(int s, std::unique_lock<std::mutex>& lock) {
    servers_[s].probing = true;
    lock.unlock();
    const bool ok = probe_(s);
    lock.lock();
    Server& server = servers_[s];
    server.probing = false;
    if (ok) {
      server.state = ServerState::kUsable;
      last_usable_ = Clock::now();
    } else {
      Rest(s);
    }
    cv_.notify_all();
  }

  void Rest(int s) {
    servers_[s].state = ServerState::kResting;
    servers_[s].retry_at = Clock::now() + absl::ToChronoNanoseconds(options_.server_retry_delay);
  }

  void RunAttempt(int job, int s, std::unique_lock<std::mutex>& lock) {
    JobRecord& record = records_[job];
    const int attempt = ++record.attempts;
    record.server = s;
    ++servers_[s].running;
    ++running_;
    lock.unlock();
    AttemptResult result = run_(job, s, attempt);
    lock.lock();
    --servers_[s].running;
    --running_;
    switch (result.outcome) {
      case AttemptOutcome::kDone:
        record.status = absl::OkStatus();
        last_usable_ = Clock::now();
        break;
      case AttemptOutcome::kJobFailed:
        record.status = result.status.ok() ? absl::UnknownError("job failed") : result.status;
        break;
      case AttemptOutcome::kServerFailed:
        record.failed_servers.push_back(s);
        // Only the first failure of a usable server sends it to rest: the
        // other attempts that were on it fail too and must not extend it.
        if (servers_[s].state == ServerState::kUsable) Rest(s);
        if (attempt >= options_.max_attempts) {
          record.status = absl::Status(
              result.status.ok() ? absl::StatusCode::kUnavailable : result.status.code(),
              absl::StrCat("gave up after ", attempt,
                           " attempts; last: ", result.status.message()));
        } else {
          pending_.push_front(job);
        }
        break;
    }
    cv_.notify_all();
  }

  void FailPending(const absl::Status& status) {
    for (int job : pending_) records_[job].status = status;
    pending_.clear();
    cv_.notify_all();
  }

  const BatchSchedulerOptions options_;
  const RunAttemptFn& run_;
  const ProbeServerFn& probe_;

  std::mutex mu_;
  std::condition_variable cv_;
  std::deque<int> pending_;
  std::vector<Server> servers_;
  std::vector<JobRecord> records_;
  int running_ = 0;
  Clock::time_point last_usable_;
};

}  // namespace

absl::Status BatchSchedulerOptions::Validate() const {
  if (num_servers < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("num_servers is ", num_servers, ", expected >= 1"));
  }
  if (parallel < 0) {
    return absl::InvalidArgumentError(absl::StrCat("parallel is ", parallel, ", expected >= 0"));
  }
  if (max_attempts < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("max_attempts is ", max_attempts, ", expected >= 1"));
  }
  if (server_retry_delay < absl::ZeroDuration() || no_server_timeout < absl::ZeroDuration()) {
    return absl::InvalidArgumentError("server_retry_delay and no_server_timeout must be >= 0");
  }
  return absl::OkStatus();
}

std::vector<JobRecord> RunBatch(int num_jobs, const BatchSchedulerOptions& options,
                                const RunAttemptFn& run, const ProbeServerFn& probe) {
  if (num_jobs <= 0) return {};
  if (absl::Status s = options.Validate(); !s.ok()) {
    std::vector<JobRecord> records(num_jobs);
    for (JobRecord& record : records) record.status = s;
    return records;
  }
  return Batch(num_jobs, options, run, probe).Run();
}

}  // namespace vo::client
