// AVX2 row kernels of pyramid.cpp (see pyramid_kernels.hpp). Compiled with -mavx2 -mfma and
// called only on CPUs that have them (simd/dispatch.hpp): this file includes nothing but the
// SIMD header and C headers, so that no inline function compiled here for AVX2 can be chosen by
// the linker for the rest of the program. Same operations in the same order as the scalar
// loops of pyramid.cpp (no fused multiply-add), so the results are bit-identical to them.
#include "pyramid_kernels.hpp"

#include "densevo/simd/simd.hpp"

#if !DENSEVO_SIMD_HAVE_AVX2
#error "pyramid_avx2.cpp must be compiled with -mavx2 -mfma"
#endif

#include <string.h>

#define DENSEVO_ROWS_NAMESPACE avx2
#include "pyramid_rows.inc"
#undef DENSEVO_ROWS_NAMESPACE

namespace densevo {
namespace kernels {
namespace avx2 {

namespace {
using namespace simd::avx2;

/// a + t (b - a), as the scalar code writes it.
inline F8 lerp(F8 a, F8 b, F8 t) { return add(a, mul(t, sub(b, a))); }

/// The depth rule of downsampleDepthRow and undistortToHalf on 8 pixels of 2x2 samples: the
/// mean of the samples within 3 % of the nearest (NaN when all are missing); *taken: lanes with
/// at least one sample taken. The minimum as `s < zmin ? s : zmin` is exactly min(s, zmin);
/// excluded samples add +0.
inline F8 nearMean(F8 s0, F8 s1, F8 s2, F8 s3, F8* taken) {
  const F8 inf = set1(infinity()), factor = set1(1.03f), nan = set1(quietNaN());
  const I8 zero = set1i(0);
  F8 zmin = min(s0, inf);
  zmin = min(s1, zmin);
  zmin = min(s2, zmin);
  zmin = min(s3, zmin);
  const F8 limit = mul(factor, zmin);
  const F8 t0 = cmpLe(s0, limit), t1 = cmpLe(s1, limit), t2 = cmpLe(s2, limit), t3 = cmpLe(s3, limit);
  const F8 sum = add(add(add(bitAnd(t0, s0), bitAnd(t1, s1)), bitAnd(t2, s2)), bitAnd(t3, s3));
  // Each true mask is -1 as an integer.
  const I8 n = sub(zero, add(add(asInt(t0), asInt(t1)), add(asInt(t2), asInt(t3))));
  const F8 any = asFloat(cmpGt(n, zero));
  *taken = any;
  return select(any, nan, div(sum, toFloat(n)));
}
}  // namespace

int undistortIntensityRow(const float* p, ptrdiff_t stride, const int32_t* base, const float* ax, const float* ay,
                          int u, int width, float* dst) {
  for (; u + 8 <= width; u += 8) {
    const I8 b = load8i(base + u);
    if (signBits(b) != 0) break;  // a negative index: outside the raw image
    const F8 fx = load8(ax + u), fy = load8(ay + u);
    F8 p00, p01, p10, p11;
    gatherPairs(p, b, p00, p01);
    gatherPairs(p + stride, b, p10, p11);
    store8(dst + u, lerp(lerp(p00, p01, fx), lerp(p10, p11, fx), fy));
  }
  return u;
}

int undistortDepthRow(const float* p, ptrdiff_t stride, const int32_t* base, const float* ax, const float* ay, int u,
                      int width, float* dst, size_t* valid) {
  const F8 tol = set1(0.02f), half = set1(0.5f);
  size_t n = 0;
  for (; u + 8 <= width; u += 8) {
    const I8 b = load8i(base + u);
    if (signBits(b) != 0) break;
    const F8 fx = load8(ax + u), fy = load8(ay + u);
    F8 a, bb, c, d;
    gatherPairs(p, b, a, bb);
    gatherPairs(p + stride, b, c, d);
    // With all four valid (ordered) min and max have no NaN to disagree about.
    const F8 lo = min(min(a, bb), min(c, d));
    const F8 hi = max(max(a, bb), max(c, d));
    const F8 all_valid = bitAnd(cmpOrdered(a, bb), cmpOrdered(c, d));
    const F8 close = cmpLe(sub(hi, lo), mul(tol, lo));
    const F8 interp = lerp(lerp(a, bb, fx), lerp(c, d, fx), fy);
    const F8 right = cmpGe(fx, half), lower = cmpGe(fy, half);
    const F8 nearest = select(lower, select(right, a, bb), select(right, c, d));
    const F8 z = select(bitAnd(all_valid, close), nearest, interp);
    store8(dst + u, z);
    n += static_cast<size_t>(popcount32(static_cast<uint32_t>(signBits(cmpOrdered(z, z)))));
  }
  *valid += n;
  return u;
}

int downsampleDepthRow(const float* r0, const float* r1, float* dst, int w) {
  int x = 0;
  for (; x + 8 <= w; x += 8) {
    F8 s0, s1, s2, s3, taken;
    deinterleave(r0 + 2 * x, s0, s1);
    deinterleave(r1 + 2 * x, s2, s3);
    store8(dst + x, nearMean(s0, s1, s2, s3, &taken));
  }
  return x;
}

int downsampleIntensityRow(const float* r0, const float* r1, float* dst, int w) {
  const F8 quarter = set1(0.25f);
  int x = 0;
  for (; x + 8 <= w; x += 8) {
    F8 s0, s1, s2, s3;
    deinterleave(r0 + 2 * x, s0, s1);
    deinterleave(r1 + 2 * x, s2, s3);
    store8(dst + x, mul(quarter, add(add(s0, s1), add(s2, s3))));
  }
  return x;
}

int gradientRow(const float* r, const float* up, const float* dn, int w, float* dst) {
  // 0.5 (a - b) as the scalar code writes it; the records are stored whole.
  const F8 half = set1(0.5f), zero = set1(0.f);
  int x = 1;
  for (; x + 8 <= w - 1; x += 8) {
    const F8 du = mul(half, sub(load8(r + x + 1), load8(r + x - 1)));
    const F8 dv = mul(half, sub(load8(dn + x), load8(up + x)));
    storeInterleaved4(dst + 4 * x, load8(r + x), du, dv, zero);
  }
  return x;
}

int undistortHalfRow(const float* pi, const float* pz, ptrdiff_t stride, const int32_t* base, const float* ax,
                     const float* ay, int u, int width, float* dst_i, float* dst_z, size_t* valid) {
  size_t n = 0;
  for (; u + 8 <= width; u += 8) {
    const I8 b = load8i(base + u);
    if (signBits(b) != 0) break;  // a negative index: outside the raw image
    const F8 fx = load8(ax + u), fy = load8(ay + u);
    F8 p00, p01, p10, p11, z00, z01, z10, z11, taken;
    gatherPairs(pi, b, p00, p01);
    gatherPairs(pi + stride, b, p10, p11);
    store8(dst_i + u, lerp(lerp(p00, p01, fx), lerp(p10, p11, fx), fy));
    gatherPairs(pz, b, z00, z01);
    gatherPairs(pz + stride, b, z10, z11);
    const F8 z = nearMean(z00, z01, z10, z11, &taken);
    store8(dst_z + u, z);
    n += static_cast<size_t>(popcount32(static_cast<uint32_t>(signBits(taken))));
  }
  *valid += n;
  return u;
}

}  // namespace avx2
}  // namespace kernels
}  // namespace densevo
