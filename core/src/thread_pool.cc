#include "thread_pool.h"

#include <algorithm>

namespace vo::internal {

ThreadPool::ThreadPool(int num_threads) {
  for (int i = 1; i < std::max(1, num_threads); ++i) {
    workers_.emplace_back([this, i] { WorkerLoop(i); });
  }
}

ThreadPool::~ThreadPool() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stop_ = true;
  }
  work_cv_.notify_all();
  for (std::thread& t : workers_) t.join();
}

void ThreadPool::Run(const std::vector<std::function<void()>>& tasks) {
  if (tasks.empty()) return;
  if (workers_.empty() || tasks.size() == 1) {
    for (const auto& task : tasks) task();
    return;
  }
  std::unique_lock<std::mutex> lock(mu_);
  tasks_ = &tasks;
  next_task_ = 0;
  pending_ = static_cast<int>(tasks.size());
  ++generation_;
  work_cv_.notify_all();
  // The caller works too, so a pool of N threads runs N tasks at once.
  while (next_task_ < tasks.size()) {
    const size_t i = next_task_++;
    lock.unlock();
    tasks[i]();
    lock.lock();
    --pending_;
  }
  done_cv_.wait(lock, [this] { return pending_ == 0; });
  tasks_ = nullptr;
}

void ThreadPool::ParallelFor(int n, const std::function<void(int, int)>& fn) {
  if (n <= 0) return;
  const int chunks = std::min(n, num_threads());
  std::vector<std::function<void()>> tasks;
  tasks.reserve(chunks);
  for (int c = 0; c < chunks; ++c) {
    const int begin = static_cast<int>(static_cast<int64_t>(n) * c / chunks);
    const int end = static_cast<int>(static_cast<int64_t>(n) * (c + 1) / chunks);
    tasks.push_back([&fn, begin, end] { fn(begin, end); });
  }
  Run(tasks);
}

void ThreadPool::WorkerLoop(int /*worker*/) {
  uint64_t seen = 0;
  std::unique_lock<std::mutex> lock(mu_);
  while (true) {
    work_cv_.wait(lock, [&] { return stop_ || (tasks_ != nullptr && generation_ != seen); });
    if (stop_) return;
    seen = generation_;
    while (tasks_ != nullptr && next_task_ < tasks_->size()) {
      const size_t i = next_task_++;
      const auto* tasks = tasks_;
      lock.unlock();
      (*tasks)[i]();
      lock.lock();
      if (--pending_ == 0) done_cv_.notify_all();
    }
  }
}

}  // namespace vo::internal
