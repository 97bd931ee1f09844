// The float kernels of the weight functions (robust.hpp, namespace kernels), written once in
// plain C++ without the standard library so that the AVX2 kernels include them too: robust.hpp
// includes this file inside densevo::kernels, the AVX2 units inside an unnamed namespace of
// their own (internal linkage, see simd/simd.hpp). No include guard; the includer has included
// <stdint.h> and <string.h>.

/// |x| (as std::abs for every value the kernels compare: -0 and NaN give the same results).
inline float absOf(float x) { return x < 0.f ? -x : x; }
/// std::max(a, b): b when a < b, else a.
inline float maxOf(float a, float b) { return a < b ? b : a; }

/// Natural logarithm of y >= 1 (finite): y = m 2^e with m in [sqrt(1/2), sqrt(2)),
/// log m = 2 atanh(t), t = (m - 1)/(m + 1), |t| < 0.172, series to t^9 (truncation below
/// 0.172^10 / 11, about 2e-9). The relative error against the exact logarithm is below 1e-6
/// over [1, FLT_MAX] (tested: test_robust.cpp, FastLogarithm).
inline float logAtLeastOne(float y) {
  int32_t bits;
  memcpy(&bits, &y, sizeof(bits));
  int32_t mbits = (bits & 0x007fffff) | 0x3f800000;  // m in [1, 2)
  // m >= sqrt(2): halve m (exponent field - 1) and count it in e. Integer arithmetic only, no
  // select, so that a loop over this function vectorises.
  const int32_t big = static_cast<int32_t>(mbits > 0x3fb504f3);
  mbits -= big << 23;
  const int32_t e = ((bits >> 23) & 0xff) - 127 + big;
  float m;
  memcpy(&m, &mbits, sizeof(m));
  const float t = (m - 1.f) / (m + 1.f);
  const float t2 = t * t;
  const float s = 1.f + t2 * (1.f / 3.f + t2 * (1.f / 5.f + t2 * (1.f / 7.f + t2 * (1.f / 9.f))));
  return 2.f * t * s + static_cast<float>(e) * 0.69314718f;
}

/// Least squares: w = 1, rho = u^2 / 2.
struct L2 {
  float weight(float) const { return 1.f; }
  float rho(float u) const { return 0.5f * u * u; }
};
/// Huber (1964): w = k / max(|u|, k); rho = u^2 / 2 for |u| <= k, k (|u| - k / 2) beyond.
struct Huber {
  float k;
  float weight(float u) const { return k / maxOf(absOf(u), k); }
  float rho(float u) const {
    const float a = absOf(u);
    return a <= k ? 0.5f * u * u : k * (a - 0.5f * k);
  }
};
/// Laplace (L1) smoothed below eps: w = 1 / max(|u|, eps); rho = u^2 / (2 eps) for
/// |u| <= eps, |u| - eps / 2 beyond.
struct Laplace {
  float eps;
  float weight(float u) const { return 1.f / maxOf(absOf(u), eps); }
  float rho(float u) const {
    const float a = absOf(u);
    return a <= eps ? 0.5f * u * u / eps : a - 0.5f * eps;
  }
};
/// Cauchy (Zhang 1997): w = 1 / (1 + (u / c)^2); rho = c^2 / 2 log(1 + (u / c)^2).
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
/// Tukey biweight (Zhang 1997): w = (1 - (u / c)^2)^2 inside |u| <= c, 0 outside;
/// rho = c^2 / 6 (1 - (1 - (u / c)^2)^3) inside, c^2 / 6 outside. Clamping 1 - (u / c)^2 at 0
/// makes the outside fall out of the same expression.
struct Tukey {
  float c;
  float weight(float u) const {
    const float x = u / c;
    const float s = maxOf(1.f - x * x, 0.f);
    return s * s;
  }
  float rho(float u) const {
    const float x = u / c;
    const float s = maxOf(1.f - x * x, 0.f);
    return c * c * (1.f / 6.f) * (1.f - s * s * s);
  }
};
/// Student-t with nu degrees of freedom (Kerl et al. 2013): w = (nu + 1) / (nu + u^2);
/// rho = (nu + 1) / 2 log(1 + u^2 / nu), the negative log-likelihood up to a constant.
struct StudentT {
  float nu;
  float weight(float u) const { return (nu + 1.f) / (nu + u * u); }
  float rho(float u) const { return 0.5f * (nu + 1.f) * logAtLeastOne(1.f + u * u / nu); }
};

