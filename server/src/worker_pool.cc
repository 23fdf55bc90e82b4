#include "worker_pool.h"

#include <glog/logging.h>

#include <utility>

namespace vo::server {

WorkerPool::WorkerPool(int num_threads)
    : num_threads_(num_threads < 1 ? 1 : num_threads), num_alive_(num_threads_) {
  threads_.reserve(num_threads_);
  for (int i = 0; i < num_threads_; ++i) threads_.emplace_back([this] { WorkerLoop(); });
}

WorkerPool::~WorkerPool() { Shutdown(); }

void WorkerPool::Post(std::function<void()> task) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (num_alive_ > 0) {
      tasks_.push_back(std::move(task));
      cv_.notify_one();
      return;
    }
  }
  VLOG(1) << "worker pool already shut down: running a late task inline";
  task();
}

void WorkerPool::Shutdown() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (stopping_) return;
    stopping_ = true;
    cv_.notify_all();
  }
  for (std::thread& t : threads_) t.join();
}

void WorkerPool::WorkerLoop() {
  std::unique_lock<std::mutex> lock(mu_);
  for (;;) {
    // Leave only when stopping, nothing is queued and no other worker is
    // running a task that could still post more.
    cv_.wait(lock, [this] { return !tasks_.empty() || (stopping_ && num_busy_ == 0); });
    if (tasks_.empty()) {
      // Posts from now on run inline: the last worker to leave flips
      // num_alive_ to 0 under the same lock that Post checks.
      --num_alive_;
      cv_.notify_all();  // wake the other workers so they can leave too
      return;
    }
    std::function<void()> task = std::move(tasks_.front());
    tasks_.pop_front();
    ++num_busy_;
    lock.unlock();
    task();
    task = nullptr;  // destroy captures outside the lock
    lock.lock();
    --num_busy_;
    if (stopping_ && num_busy_ == 0 && tasks_.empty()) cv_.notify_all();
  }
}

}  // namespace vo::server
