/// @file thread_pool.cpp
/// The process-wide policy of the thread pools: how long idle workers spin.
#include "densevo/parallel/thread_pool.hpp"

#include <atomic>
#include <cerrno>
#include <cstdlib>
#include <stdexcept>
#include <string>

namespace densevo {
namespace {

/// The spin time in force; < 0 until the first use or setThreadPoolSpinMicroseconds.
std::atomic<long>& spinSetting() {
  static std::atomic<long> us{-1};
  return us;
}

}  // namespace

long parseSpinMicroseconds(const char* text) noexcept {
  if (text == nullptr || *text == '\0') return -1;
  char* end = nullptr;
  errno = 0;
  const long v = std::strtol(text, &end, 10);
  if (end == text || *end != '\0' || v < 0) return -1;
  if (errno == ERANGE || v > kMaxSpinMicroseconds) return kMaxSpinMicroseconds;
  return v;
}

long threadPoolSpinMicroseconds() noexcept {
  std::atomic<long>& setting = spinSetting();
  const long us = setting.load(std::memory_order_relaxed);
  if (us >= 0) return us;
  // First use without a setting: the environment, else the default. A concurrent
  // setThreadPoolSpinMicroseconds wins over it.
  const long from_env = parseSpinMicroseconds(std::getenv("DENSEVO_SPIN_US"));
  long expected = -1;
  setting.compare_exchange_strong(expected, from_env >= 0 ? from_env : kDefaultSpinMicroseconds,
                                  std::memory_order_relaxed);
  return setting.load(std::memory_order_relaxed);
}

void setThreadPoolSpinMicroseconds(long us) {
  if (us < 0 || us > kMaxSpinMicroseconds)
    throw std::invalid_argument("spin_us: expected 0.." + std::to_string(kMaxSpinMicroseconds) +
                                " microseconds, got " + std::to_string(us));
  spinSetting().store(us, std::memory_order_relaxed);
}

}  // namespace densevo
