// The fork-join pool: every chunk runs exactly once, whatever the number of threads and
// chunks, and consecutive passes give each thread its own share of the chunks again.
#include "densevo/parallel/thread_pool.hpp"

#include <gtest/gtest.h>

#include <atomic>
#include <cstdlib>
#include <stdexcept>
#include <chrono>
#include <thread>
#include <vector>

#if defined(__unix__) || defined(__APPLE__)
#include <sys/wait.h>
#include <unistd.h>
#endif

using namespace densevo;

TEST(ThreadPool, EveryChunkRunsExactlyOnce) {
  for (int threads : {1, 2, 3, 4}) {
    ThreadPool pool(threads);
    for (int n : {0, 1, 2, 3, 5, 7, 16, 100}) {
      for (int rep = 0; rep < 50; ++rep) {
        std::vector<std::atomic<int>> calls(static_cast<std::size_t>(n));
        auto f = [&](int k) {
          ASSERT_GE(k, 0);
          ASSERT_LT(k, n);
          calls[static_cast<std::size_t>(k)].fetch_add(1);
        };
        pool.run(n, f);
        for (int k = 0; k < n; ++k) ASSERT_EQ(calls[static_cast<std::size_t>(k)].load(), 1) << "threads " << threads << " n " << n << " chunk " << k;
      }
    }
  }
}

TEST(ThreadPool, ParallelRangesCoverTheRangeOnce) {
  for (int threads : {1, 2}) {
    for (int count : {0, 1, 9, 480}) {
      std::vector<std::atomic<int>> hits(static_cast<std::size_t>(count));
      parallelRanges(threads, 8, count, [&](int b, int e) {
        for (int i = b; i < e; ++i) hits[static_cast<std::size_t>(i)].fetch_add(1);
      });
      for (int i = 0; i < count; ++i) ASSERT_EQ(hits[static_cast<std::size_t>(i)].load(), 1);
    }
  }
}

TEST(ThreadPool, EachThreadTakesItsOwnShareFirst) {
  // Chunk k's data stays in the cache of the core that wrote it when the next pass over the
  // same chunks gives chunk k to the same thread: the calling thread owns the first half of
  // the chunks and the worker the second, and each takes its own share first (in order), then
  // what is left of the other's. Chunk 0 here holds the calling thread until a chunk has
  // started on the worker, so the worker's first chunk is not decided by who came first: it
  // must be the first of its own share, chunk 8. (With chunks handed out in arrival order,
  // it would be chunk 1.)
  ThreadPool pool(2);
  constexpr int kChunks = 16;
  const std::thread::id caller = std::this_thread::get_id();
  for (int pass = 0; pass < 20; ++pass) {
    std::atomic<int> worker_first{-1};
    auto f = [&](int k) {
      if (std::this_thread::get_id() != caller) {
        int none = -1;
        worker_first.compare_exchange_strong(none, k);
      } else if (k == 0) {
        const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(10);
        while (worker_first.load() < 0 && std::chrono::steady_clock::now() < give_up) std::this_thread::yield();
      }
    };
    pool.run(kChunks, f);
    ASSERT_EQ(worker_first.load(), kChunks / 2) << "pass " << pass;
  }
}

TEST(ThreadPool, LocalPoolsAreKeptPerSize) {
  // A caller that alternates thread counts gets the same pool back for each count, so its
  // workers are not stopped and started at every switch; beyond kMaxLocalPools sizes the least
  // recently used one is dropped. Run on a thread of its own so that other tests' pools do not
  // count.
  std::thread([] {
    const long before = ThreadPool::constructed();
    for (int rep = 0; rep < 5; ++rep) {
      EXPECT_EQ(ThreadPool::local(2).threads(), 2);
      EXPECT_EQ(ThreadPool::local(3).threads(), 3);
    }
    EXPECT_EQ(ThreadPool::constructed() - before, 2);  // one pool per size, not one per switch
    // More sizes than are kept: 2 was used last of the first two, so 3 is dropped first.
    static_assert(ThreadPool::kMaxLocalPools == 4, "the sizes below assume four pools");
    EXPECT_EQ(ThreadPool::local(2).threads(), 2);
    for (int n : {4, 5, 6}) EXPECT_EQ(ThreadPool::local(n).threads(), n);
    EXPECT_EQ(ThreadPool::constructed() - before, 5);
    EXPECT_EQ(ThreadPool::local(2).threads(), 2);  // still kept
    EXPECT_EQ(ThreadPool::constructed() - before, 5);
    EXPECT_EQ(ThreadPool::local(3).threads(), 3);  // built again
    EXPECT_EQ(ThreadPool::constructed() - before, 6);
    std::atomic<int> calls{0};
    parallelFor(3, 10, [&](int) { calls.fetch_add(1); });
    EXPECT_EQ(calls.load(), 10);
    EXPECT_EQ(ThreadPool::constructed() - before, 6);
  }).join();
}

#if defined(__unix__) || defined(__APPLE__)
TEST(ThreadPool, ForkedChildMakesNewWorkers) {
  // A child forked after the pools were made has none of their workers; it must make new
  // ones rather than wait for the old ones forever. A hanging child is killed by the alarm.
  std::atomic<int> calls{0};
  parallelFor(2, 8, [&](int) { calls.fetch_add(1); });
  parallelFor(3, 8, [&](int) { calls.fetch_add(1); });
  ASSERT_EQ(calls.load(), 16);
  const pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    alarm(20);
    std::atomic<int> child_calls{0};
    for (int rep = 0; rep < 3; ++rep) {
      parallelFor(2, 8, [&](int) { child_calls.fetch_add(1); });
      parallelFor(3, 8, [&](int) { child_calls.fetch_add(1); });
    }
    _exit(child_calls.load() == 48 ? 0 : 1);
  }
  int status = 0;
  ASSERT_EQ(waitpid(pid, &status, 0), pid);
  ASSERT_TRUE(WIFEXITED(status)) << "the child hung or crashed (signal "
                                 << (WIFSIGNALED(status) ? WTERMSIG(status) : 0) << ")";
  EXPECT_EQ(WEXITSTATUS(status), 0);
  // The parent's own pools still work.
  parallelFor(2, 8, [&](int) { calls.fetch_add(1); });
  EXPECT_EQ(calls.load(), 24);
}
#endif

TEST(ThreadPoolSpin, EnvironmentValuesParseAsDocumented) {
  EXPECT_EQ(parseSpinMicroseconds(nullptr), -1);
  EXPECT_EQ(parseSpinMicroseconds(""), -1);
  EXPECT_EQ(parseSpinMicroseconds("0"), 0);
  EXPECT_EQ(parseSpinMicroseconds("2500"), 2500);
  EXPECT_EQ(parseSpinMicroseconds("-1"), -1);
  EXPECT_EQ(parseSpinMicroseconds("12ms"), -1);
  EXPECT_EQ(parseSpinMicroseconds("fast"), -1);
  EXPECT_EQ(parseSpinMicroseconds("99999999999"), kMaxSpinMicroseconds);
  EXPECT_EQ(parseSpinMicroseconds("99999999999999999999999"), kMaxSpinMicroseconds);
}

TEST(ThreadPoolSpin, SettingReplacesTheDefaultAndIsValidated) {
  const long before = threadPoolSpinMicroseconds();
  // Without a setting the value is DENSEVO_SPIN_US when valid, else the default.
  const long env = parseSpinMicroseconds(std::getenv("DENSEVO_SPIN_US"));
  if (env < 0) EXPECT_EQ(before, kDefaultSpinMicroseconds);
  EXPECT_THROW(setThreadPoolSpinMicroseconds(-1), std::invalid_argument);
  EXPECT_THROW(setThreadPoolSpinMicroseconds(kMaxSpinMicroseconds + 1), std::invalid_argument);
  EXPECT_EQ(threadPoolSpinMicroseconds(), before);
  setThreadPoolSpinMicroseconds(0);
  EXPECT_EQ(threadPoolSpinMicroseconds(), 0);
  // Pools whose workers sleep at once still run every chunk exactly once.
  ThreadPool pool(3);
  for (int rep = 0; rep < 200; ++rep) {
    std::vector<std::atomic<int>> calls(17);
    auto f = [&](int k) { calls[static_cast<std::size_t>(k)].fetch_add(1); };
    pool.run(17, f);
    for (auto& c : calls) ASSERT_EQ(c.load(), 1) << "pass " << rep;
  }
  setThreadPoolSpinMicroseconds(1234);
  EXPECT_EQ(threadPoolSpinMicroseconds(), 1234);
  setThreadPoolSpinMicroseconds(before);
  EXPECT_EQ(threadPoolSpinMicroseconds(), before);
}
