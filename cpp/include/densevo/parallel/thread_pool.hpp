/// @file thread_pool.hpp
/// A small fork-join pool for the per-pixel passes of one alignment. Work is split into more
/// chunks than threads. Each thread owns a fixed contiguous share of the chunks and takes them
/// first, in order; a thread that runs out takes the remaining chunks of the others. So in
/// consecutive passes over the same chunks (residuals, then their scale, then the normal
/// equations; or the rows of one image level, then of the next) chunk k is usually handled by
/// the same core and its data is still in that core's cache, while on a shared machine a
/// descheduled thread still delays only its current chunk. Idle workers spin, yielding the
/// core at every turn so that they do not take the time slices other threads need
/// (busy-waiting barriers made two threads ten times slower than one on a loaded machine),
/// and sleep on a condition variable when no work has come for threadPoolSpinMicroseconds()
/// (a policy of the process, see setThreadPoolSpinMicroseconds).
///
/// This module (parallel/) is the lowest layer of the library: image/, odometry/ and optim/
/// use it; it uses none of them.
#pragma once

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdlib>
#include <condition_variable>
#include <cstdint>
#include <memory>
#include <mutex>
#include <thread>
#include <vector>

#if defined(__unix__) || defined(__APPLE__)
#include <pthread.h>
#define DENSEVO_POOL_ATFORK 1
#endif

namespace densevo {

/// Default of threadPoolSpinMicroseconds: a frame interval at 30 Hz, so that a tracker that
/// gets its next frame within that finds its workers awake (OpenMP runtimes spin before
/// blocking too: KMP_BLOCKTIME is 200 ms). The cost is a core kept busy (yielding to any other
/// runnable thread) for up to that long after the last pass.
constexpr long kDefaultSpinMicroseconds = 30000;
/// Upper bound of the spin time (10 s).
constexpr long kMaxSpinMicroseconds = 10'000'000;

/// How long an idle worker of any pool spins before it sleeps, in microseconds (0 = sleep at
/// once, which makes every pass pay the wake-up of its workers: slower, but an idle process
/// then keeps no core awake, e.g. on battery). Precedence, highest first:
///  1. the last setThreadPoolSpinMicroseconds call of the process;
///  2. the environment variable DENSEVO_SPIN_US, read once at the first use (an integer in
///     0..kMaxSpinMicroseconds; other values are ignored);
///  3. kDefaultSpinMicroseconds (30000).
long threadPoolSpinMicroseconds() noexcept;
/// Sets the spin time of every pool, existing ones included (they use it from their next idle
/// period). Throws std::invalid_argument unless 0 <= us <= kMaxSpinMicroseconds.
void setThreadPoolSpinMicroseconds(long us);
/// The value of a DENSEVO_SPIN_US string: its integer when it is one in 0..kMaxSpinMicroseconds
/// (larger ones are clamped), otherwise -1 (ignored). nullptr and "" give -1.
long parseSpinMicroseconds(const char* text) noexcept;

class ThreadPool {
 public:
  /// `threads` in total, the calling thread included (so threads - 1 workers).
  explicit ThreadPool(int threads)
      : shares_(static_cast<std::size_t>(std::max(threads, 1))), fork_generation_(forkGeneration()) {
    created().fetch_add(1, std::memory_order_relaxed);
    for (int i = 1; i < threads; ++i) workers_.emplace_back([this, i] { workerLoop(i); });
  }
  ~ThreadPool() {
    {
      std::lock_guard<std::mutex> lock(m_);
      stop_ = true;
      generation_.fetch_add(1, std::memory_order_release);
    }
    cv_work_.notify_all();
    for (auto& t : workers_) t.join();
  }
  ThreadPool(const ThreadPool&) = delete;
  ThreadPool& operator=(const ThreadPool&) = delete;

  int threads() const { return static_cast<int>(workers_.size()) + 1; }

  /// How many pools the process has constructed so far (a diagnostic: workers are started
  /// once per pool).
  static long constructed() { return created().load(std::memory_order_relaxed); }

  /// The calling thread's own pool of `threads` threads, created on first use and kept for the
  /// life of the thread: frame preparation and alignment run many short passes per frame, and
  /// starting threads for each would cost more than the passes. Each calling thread has its
  /// own pools, so threads that align different frames never share one. A thread keeps the
  /// pools of its kMaxLocalPools most recently used sizes, so a caller that alternates thread
  /// counts (frames built with one, aligned with another; or timing 1 against 2 threads) does
  /// not start and stop threads at every switch; the least recently used size is dropped
  /// beyond that. Not for use from inside a job of the same pool.
  ///
  /// After fork() the child has none of the pools' workers: pools made before the fork are
  /// abandoned there (neither used nor destroyed, since destroying one would join threads that
  /// do not exist) and new ones are made, so that a forked child (Python's multiprocessing)
  /// does not wait forever for a worker.
  static ThreadPool& local(int threads) {
    thread_local std::vector<std::unique_ptr<ThreadPool>> pools;  // most recently used first
    const unsigned generation = forkGeneration();
    if (!pools.empty() && pools.front()->fork_generation_ != generation) {
      for (auto& p : pools) p.release();  // abandoned: see above
      pools.clear();
    }
    for (std::size_t i = 0; i < pools.size(); ++i) {
      if (pools[i]->threads() == threads) {
        std::rotate(pools.begin(), pools.begin() + static_cast<std::ptrdiff_t>(i),
                    pools.begin() + static_cast<std::ptrdiff_t>(i) + 1);
        return *pools.front();
      }
    }
    if (pools.size() >= kMaxLocalPools) pools.pop_back();
    pools.insert(pools.begin(), std::make_unique<ThreadPool>(threads));
    return *pools.front();
  }

  /// How many pools of different sizes ThreadPool::local keeps per calling thread.
  static constexpr std::size_t kMaxLocalPools = 4;

  /// Calls f(k) for every k in [0, n), on the calling thread and the workers; returns when
  /// all calls have finished. Not reentrant. No allocation: the job is passed by address.
  template <class F>
  void run(int n, F& f) {
    if (workers_.empty()) {
      for (int k = 0; k < n; ++k) f(k);
      return;
    }
    const Job job{&f, [](void* ctx, int k) { (*static_cast<F*>(ctx))(k); }};
    {
      std::lock_guard<std::mutex> lock(m_);
      job_ = job;
      const int parts = static_cast<int>(shares_.size());
      for (int p = 0; p < parts; ++p) {
        shares_[p].next.store(static_cast<int>(static_cast<long long>(n) * p / parts), std::memory_order_relaxed);
        shares_[p].end = static_cast<int>(static_cast<long long>(n) * (p + 1) / parts);
      }
      active_.store(static_cast<int>(workers_.size()), std::memory_order_relaxed);
      generation_.fetch_add(1, std::memory_order_release);
    }
    cv_work_.notify_all();
    work(job, 0);
    // The workers usually finish within microseconds of the caller: wait for them by polling
    // first, since a blocked caller pays a wake-up latency of tens of microseconds per pass.
    for (int i = 0; i < 20000 && active_.load(std::memory_order_acquire) != 0; ++i)
      if (i >= 64) std::this_thread::yield();
    std::unique_lock<std::mutex> lock(m_);
    cv_done_.wait(lock, [this] { return active_.load(std::memory_order_acquire) == 0; });
    job_ = Job{};
  }

 private:
  struct Job {
    void* ctx = nullptr;
    void (*fn)(void*, int) = nullptr;
  };

  /// A thread's share of the chunks of the current pass, [first, end): `next` is the next
  /// chunk not yet taken, by the owner or by another thread. On its own cache line.
  struct alignas(64) Share {
    std::atomic<int> next{0};
    int end = 0;
  };

  /// Participant `self` (0 = the calling thread) takes the chunks of its own share, then those
  /// left in the other shares. Every chunk is claimed once, by a fetch_add on its share.
  void work(const Job& job, int self) {
    const int parts = static_cast<int>(shares_.size());
    for (int d = 0; d < parts; ++d) {
      Share& sh = shares_[(self + d) % parts];
      for (int k = sh.next.fetch_add(1, std::memory_order_relaxed); k < sh.end;
           k = sh.next.fetch_add(1, std::memory_order_relaxed))
        job.fn(job.ctx, k);
    }
  }

  void workerLoop(int self) {
    std::uint64_t seen = 0;
    for (;;) {
      // Spin (yielding the core to any other runnable thread) before sleeping: passes follow
      // each other within microseconds during an alignment, while waking a sleeping thread
      // takes 0.1-0.5 ms on a virtual machine (its idle CPU has been halted). See
      // threadPoolSpinMicroseconds().
      if (generation_.load(std::memory_order_acquire) == seen) {
        const auto until = std::chrono::steady_clock::now() + std::chrono::microseconds(threadPoolSpinMicroseconds());
        for (int i = 0; generation_.load(std::memory_order_acquire) == seen; ++i) {
          std::this_thread::yield();
          if ((i & 63) == 63 && std::chrono::steady_clock::now() >= until) break;
        }
      }
      Job job;
      {
        std::unique_lock<std::mutex> lock(m_);
        cv_work_.wait(lock, [&] { return generation_.load(std::memory_order_acquire) != seen; });
        seen = generation_.load(std::memory_order_acquire);
        if (stop_) return;
        job = job_;
      }
      if (job.fn) work(job, self);
      if (active_.fetch_sub(1, std::memory_order_acq_rel) == 1) {
        // Under the mutex: the caller either has not checked the count yet or already waits.
        std::lock_guard<std::mutex> lock(m_);
        cv_done_.notify_one();
      }
    }
  }

  /// How many times this process or its ancestors have forked since the first pool was made
  /// (a pthread_atfork child handler counts them).
  static unsigned forkGeneration() {
    static std::atomic<unsigned> forks{0};
#if DENSEVO_POOL_ATFORK
    static const int registered =
        pthread_atfork(nullptr, nullptr, [] { forks.fetch_add(1, std::memory_order_relaxed); });
    (void)registered;
#endif
    return forks.load(std::memory_order_relaxed);
  }

  static std::atomic<long>& created() {
    static std::atomic<long> n{0};
    return n;
  }

  std::vector<std::thread> workers_;
  std::mutex m_;
  std::condition_variable cv_work_, cv_done_;
  Job job_;
  std::vector<Share> shares_;  // one per participant, the calling thread first
  std::atomic<int> active_{0};
  bool stop_ = false;
  std::atomic<std::uint64_t> generation_{0};
  unsigned fork_generation_;  // forkGeneration() when the pool was made
};

/// Calls f(k) for k in [0, n): serially when threads <= 1 or n <= 1, otherwise on the calling
/// thread's pool (ThreadPool::local). f must be safe to call concurrently for different k.
template <class F>
void parallelFor(int threads, int n, F&& f) {
  if (threads <= 1 || n <= 1) {
    for (int k = 0; k < n; ++k) f(k);
    return;
  }
  ThreadPool::local(threads).run(n, f);
}

/// Splits [0, count) into `parts` contiguous ranges and calls f(begin, end) for each, in
/// parallel as parallelFor. parts is clamped to [1, count].
template <class F>
void parallelRanges(int threads, int parts, int count, F&& f) {
  parts = std::max(1, std::min(parts, count));
  parallelFor(threads, parts, [&](int k) {
    const int b = static_cast<int>(static_cast<long long>(count) * k / parts);
    const int e = static_cast<int>(static_cast<long long>(count) * (k + 1) / parts);
    f(b, e);
  });
}

}  // namespace densevo
