#ifndef VO_SERVER_SRC_WORKER_POOL_H_
#define VO_SERVER_SRC_WORKER_POOL_H_

#include <condition_variable>
#include <deque>
#include <functional>
#include <mutex>
#include <thread>
#include <vector>

namespace vo::server {

// A fixed set of threads running posted tasks in FIFO order. Engine work and
// image decoding run here, never on gRPC's callback threads (whose reactions
// must stay short). Ordering per session is the Session's job; the pool only
// guarantees that every posted task runs exactly once.
//
// Thread-safe. Tasks must not throw.
class WorkerPool {
 public:
  explicit WorkerPool(int num_threads);
  // Shutdown().
  ~WorkerPool();

  WorkerPool(const WorkerPool&) = delete;
  WorkerPool& operator=(const WorkerPool&) = delete;

  void Post(std::function<void()> task);

  // Runs every queued task (including tasks those tasks post) and joins the
  // threads. Once the workers have left, Post runs tasks inline on the
  // caller's thread, so late work still completes. Idempotent.
  void Shutdown();

  int num_threads() const { return num_threads_; }

 private:
  void WorkerLoop();

  const int num_threads_;
  std::mutex mu_;
  std::condition_variable cv_;
  std::deque<std::function<void()>> tasks_;
  int num_busy_ = 0;
  bool stopping_ = false;
  int num_alive_;  // workers that have not left WorkerLoop
  std::vector<std::thread> threads_;
};

}  // namespace vo::server

#endif  // VO_SERVER_SRC_WORKER_POOL_H_
