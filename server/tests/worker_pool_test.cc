#include "worker_pool.h"

#include <gtest/gtest.h>

#include <atomic>
#include <thread>

namespace vo::server {
namespace {

TEST(WorkerPool, RunsEveryTaskBeforeShutdownReturns) {
  std::atomic<int> count{0};
  WorkerPool pool(2);
  for (int i = 0; i < 1000; ++i) pool.Post([&count] { count.fetch_add(1); });
  pool.Shutdown();
  EXPECT_EQ(count.load(), 1000);
}

TEST(WorkerPool, TasksPostedByTasksRunToo) {
  std::atomic<int> count{0};
  WorkerPool pool(3);
  for (int i = 0; i < 10; ++i) {
    pool.Post([&pool, &count] {
      count.fetch_add(1);
      pool.Post([&count] { count.fetch_add(10); });
    });
  }
  pool.Shutdown();
  EXPECT_EQ(count.load(), 110);
}

TEST(WorkerPool, PostAfterShutdownRunsInline) {
  WorkerPool pool(1);
  pool.Shutdown();
  const std::thread::id caller = std::this_thread::get_id();
  std::thread::id ran_on;
  pool.Post([&ran_on] { ran_on = std::this_thread::get_id(); });
  EXPECT_EQ(ran_on, caller);
  pool.Shutdown();  // idempotent
}

}  // namespace
}  // namespace vo::server
