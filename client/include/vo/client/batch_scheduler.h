#ifndef VO_CLIENT_BATCH_SCHEDULER_H_
#define VO_CLIENT_BATCH_SCHEDULER_H_

#include <functional>
#include <vector>

#include "absl/status/status.h"
#include "absl/time/time.h"

namespace vo::client {

// How one attempt of a job on one server ended.
enum class AttemptOutcome {
  kDone,          // the job is finished; its output is written
  kServerFailed,  // the server (or the link to it) failed: retry elsewhere
  kJobFailed,     // the job itself is bad (bad input, rejected frames): no retry
};

struct AttemptResult {
  AttemptOutcome outcome = AttemptOutcome::kDone;
  absl::Status status;  // why, for the two failures
};

struct BatchSchedulerOptions {
  int num_servers = 1;
  // Attempts running at once, over all servers; 0 = one per server.
  int parallel = 0;
  // Attempts of one job, over all servers, before it is given up. A server
  // failure costs an attempt; a job failure ends the job at once.
  int max_attempts = 3;
  // A server that failed (or did not answer its probe) is probed again after
  // this long; until then it gets no work.
  absl::Duration server_retry_delay = absl::Seconds(2);
  // When no server has been usable for this long and jobs are waiting, they
  // fail with UNAVAILABLE instead of waiting for ever.
  absl::Duration no_server_timeout = absl::Seconds(30);

  // InvalidArgument naming the bad field.
  absl::Status Validate() const;
};

// The end of one job.
struct JobRecord {
  absl::Status status;  // OK when done
  int server = -1;      // server of the last attempt (-1: never started)
  int attempts = 0;     // attempts started
  // Servers whose attempt failed, in order (a job that needed one retry
  // lists the server that died).
  std::vector<int> failed_servers;
};

// Called on a worker thread, at most `parallel` at once, never twice at the
// same time for one job. `attempt` counts from 1.
using RunAttemptFn = std::function<AttemptResult(int job, int server, int attempt)>;
// True when `server` can take work (a health check). Called on a worker
// thread before a server's first job and after each of its failures.
using ProbeServerFn = std::function<bool(int server)>;

// Distributes whole jobs (sequences) over servers and resubmits a job to
// another server when its server fails, so every job ends exactly once: done,
// or failed with the reason.
//
// Placement: a waiting job goes to the usable server with the fewest running
// attempts, preferring servers it has not failed on; lower index on ties.
// Retried jobs go to the front of the queue. A server is usable once a probe
// said so and until an attempt on it fails; then it rests for
// server_retry_delay and is probed again. A server due for a probe is probed
// before a second attempt is stacked on a busy server.
//
// Blocks until every job has ended. Returns one record per job, by job index.
// `run` and `probe` must be thread-safe; they are called without any lock
// held. Never returns an error itself: InvalidArgument options fail every job.
std::vector<JobRecord> RunBatch(int num_jobs, const BatchSchedulerOptions& options,
                                const RunAttemptFn& run, const ProbeServerFn& probe);

}  // namespace vo::client

#endif  // VO_CLIENT_BATCH_SCHEDULER_H_
