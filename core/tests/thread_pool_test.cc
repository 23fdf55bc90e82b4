#include "thread_pool.h"

#include <gtest/gtest.h>

#include <atomic>
#include <numeric>
#include <vector>

namespace vo::internal {
namespace {

TEST(ThreadPool, ParallelForCoversEveryIndexOnce) {
  for (int threads : {1, 2, 3}) {
    ThreadPool pool(threads);
    EXPECT_EQ(pool.num_threads(), threads);
    for (int n : {0, 1, 2, 7, 1000}) {
      std::vector<int> hits(n, 0);
      pool.ParallelFor(n, [&](int begin, int end) {
        for (int i = begin; i < end; ++i) ++hits[i];
      });
      EXPECT_EQ(std::accumulate(hits.begin(), hits.end(), 0), n);
      for (int h : hits) EXPECT_EQ(h, 1);
    }
  }
}

TEST(ThreadPool, RunsAllTasksRepeatedly) {
  ThreadPool pool(2);
  std::atomic<int> count{0};
  for (int round = 0; round < 200; ++round) {
    std::vector<std::function<void()>> tasks(5, [&] { ++count; });
    pool.Run(tasks);
  }
  EXPECT_EQ(count.load(), 1000);
}

}  // namespace
}  // namespace vo::internal
