/// @file kernels.hpp
/// Float kernels of the robust weight functions for the alignment's inner loops: the same
/// w(u) and rho(u) as RobustWeight (robust/robust.hpp, tested against each other), written
/// branch-free on one type each so that a loop over residuals vectorises. rho uses a fast
/// logarithm (relative error < 1e-6) because the cost is evaluated for every residual at every
/// iteration.
#pragma once

#include "densevo/robust/robust.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>

namespace densevo {
namespace kernels {

/// Natural logarithm of y >= 1 (finite): y = m 2^e with m in [sqrt(1/2), sqrt(2)),
/// log m = 2 atanh(t), t = (m - 1)/(m + 1), |t| < 0.172, series to t^9.
inline float logAtLeastOne(float y) {
  std::int32_t bits;
  std::memcpy(&bits, &y, sizeof(bits));
  std::int32_t mbits = (bits & 0x007fffff) | 0x3f800000;  // m in [1, 2)
  // m >= sqrt(2): halve m (exponent field - 1) and count it in e. Integer arithmetic only, no
  // select, so that a loop over this function vectorises.
  const std::int32_t big = static_cast<std::int32_t>(mbits > 0x3fb504f3);
  mbits -= big << 23;
  const std::int32_t e = ((bits >> 23) & 0xff) - 127 + big;
  float m;
  std::memcpy(&m, &mbits, sizeof(m));
  const float t = (m - 1.f) / (m + 1.f);
  const float t2 = t * t;
  const float s = 1.f + t2 * (1.f / 3.f + t2 * (1.f / 5.f + t2 * (1.f / 7.f + t2 * (1.f / 9.f))));
  return 2.f * t * s + static_cast<float>(e) * 0.69314718f;
}

struct L2 {
  float weight(float) const { return 1.f; }
  float rho(float u) const { return 0.5f * u * u; }
};
struct Huber {
  float k;
  float weight(float u) const { return k / std::max(std::abs(u), k); }
  float rho(float u) const {
    const float a = std::abs(u);
    return a <= k ? 0.5f * u * u : k * (a - 0.5f * k);
  }
};
struct Laplace {
  float eps;
  float weight(float u) const { return 1.f / std::max(std::abs(u), eps); }
  float rho(float u) const {
    const float a = std::abs(u);
    return a <= eps ? 0.5f * u * u / eps : a - 0.5f * eps;
  }
};
struct Cauchy {
  float c;
  float weight(float u) const {
    const float x = u / c;
    return 1.f / (1.f + x * x);
  }
  float rho(float u) const {
    const float x = u / c;
    return 0.5f * c * c * logAtLeastOne(1.f + x * x);
  }
};
struct Tukey {
  float c;
  float weight(float u) const {
    const float x = u / c;
    const float s = std::max(1.f - x * x, 0.f);
    return s * s;
  }
  float rho(float u) const {
    const float x = u / c;
    const float s = std::max(1.f - x * x, 0.f);
    return c * c * (1.f / 6.f) * (1.f - s * s * s);
  }
};
struct StudentT {
  float nu;
  float weight(float u) const { return (nu + 1.f) / (nu + u * u); }
  float rho(float u) const { return 0.5f * (nu + 1.f) * logAtLeastOne(1.f + u * u / nu); }
};

/// Calls f(kernel) with the kernel of `w`: one switch outside the loop.
template <class F>
decltype(auto) dispatch(const RobustWeight& w, F&& f) {
  switch (w.type) {
    case WeightFunction::L2: return f(L2{});
    case WeightFunction::Huber: return f(Huber{w.param});
    case WeightFunction::Laplace: return f(Laplace{w.param});
    case WeightFunction::Cauchy: return f(Cauchy{w.param});
    case WeightFunction::Tukey: return f(Tukey{w.param});
    case WeightFunction::StudentT: break;
  }
  return f(StudentT{w.param});
}

}  // namespace kernels
}  // namespace densevo
