// Timing helpers shared by the bench programs.
#pragma once

#include <algorithm>
#include <chrono>
#include <vector>

namespace densevo::bench {

using Clock = std::chrono::steady_clock;

/// Milliseconds from a to b.
inline double ms(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double, std::milli>(b - a).count();
}

/// The upper median of v (the element at size / 2 after sorting); 0 for an empty v.
inline double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0.0 : v[v.size() / 2];
}

}  // namespace densevo::bench
