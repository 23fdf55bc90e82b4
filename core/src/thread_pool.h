#ifndef VO_CORE_SRC_THREAD_POOL_H_
#define VO_CORE_SRC_THREAD_POOL_H_

#include <condition_variable>
#include <functional>
#include <mutex>
#include <thread>
#include <vector>

namespace vo::internal {

// A tiny fixed pool owned by one engine. Work is split into as many contiguous
// chunks as there are threads and the calling thread runs one of them, so a
// pool of 1 has no threads at all. Callers make results independent of the
// split by writing each index's result to its own slot.
class ThreadPool {
 public:
  explicit ThreadPool(int num_threads);
  ~ThreadPool();
  ThreadPool(const ThreadPool&) = delete;
  ThreadPool& operator=(const ThreadPool&) = delete;

  int num_threads() const { return static_cast<int>(workers_.size()) + 1; }

  // Calls fn(begin, end) over [0, n) in num_threads() chunks; returns when all are done.
  void ParallelFor(int n, const std::function<void(int, int)>& fn);
  // Runs the tasks concurrently (up to num_threads() at once); returns when all are done.
  void Run(const std::vector<std::function<void()>>& tasks);

 private:
  void WorkerLoop(int worker);

  std::vector<std::thread> workers_;
  std::mutex mu_;
  std::condition_variable work_cv_;
  std::condition_variable done_cv_;
  const std::vector<std::function<void()>>* tasks_ = nullptr;  // guarded by mu_
  size_t next_task_ = 0;                                       // guarded by mu_
  int pending_ = 0;                                            // guarded by mu_
  uint64_t generation_ = 0;                                    // guarded by mu_
  bool stop_ = false;                                          // guarded by mu_
};

}  // namespace vo::internal

#endif  // VO_CORE_SRC_THREAD_POOL_H_
