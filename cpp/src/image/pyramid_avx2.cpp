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
/// The offsets of the 8 bases b from the first one, when all lie in 0..max_offset and the
/// windows at b_0 (and one row below) lie inside the image (b_0 <= window_end): then every
/// pair p[b], p[b + 1] of the group is in the window p[b_0 .. b_0 + max_offset + 1]. Returns
/// false otherwise (the bases cross a raw row: the group's source points straddle two rows).
inline bool windowOffsets(I8 b, ptrdiff_t window_end, int32_t max_offset, I8* offsets) {
  const int32_t b0 = _mm256_cvtsi256_si32(b.v);
  if (b0 > window_end) return false;
  const I8 rel = sub(b, set1i(b0));
  *offsets = rel;
  return (signBits(cmpGt(rel, set1i(max_offset))) | signBits(cmpGt(set1i(0), rel))) == 0;
}

/// first = (w[rel_0], ..., w[rel_7]), second = (w[rel_0 + 1], ..., w[rel_7 + 1]) of the 16
/// floats w from p (every rel in 0..14): two loads and four lane permutes take the place of
/// gatherPairs, which costs several times as much on AMD's cores. The same values are read, so
/// the results are those of the gathers.
inline void windowPairs(const float* p, I8 rel, F8& first, F8& second) {
  const F8 w0 = load8(p), w1 = load8(p + 8);
  const I8 seven = set1i(7);
  const I8 next = add(rel, set1i(1));
  // permute takes the low 3 bits of each index: lane k of w0 or of w1, chosen by rel >= 8.
  first = select(asFloat(cmpGt(rel, seven)), permute(w0, rel), permute(w1, rel));
  second = select(asFloat(cmpGt(next, seven)), permute(w0, next), permute(w1, next));
}

/// windowPairs from the 24 floats w from p (every rel in 0..22), for the bases of a half-size
/// map, which step by about 2 raw pixels.
inline void windowPairs24(const float* p, I8 rel, F8& first, F8& second) {
  const F8 w0 = load8(p), w1 = load8(p + 8), w2 = load8(p + 16);
  const I8 seven = set1i(7), fifteen = set1i(15);
  auto pick = [&](I8 r) {
    const F8 low = select(asFloat(cmpGt(r, seven)), permute(w0, r), permute(w1, r));
    return select(asFloat(cmpGt(r, fifteen)), low, permute(w2, r));
  };
  first = pick(rel);
  second = pick(add(rel, set1i(1)));
}

/// The four raw texels around each of the 8 lanes' source points: (p00, p01) from the row at
/// the bases and (p10, p11) from the row below, by windows where the bases allow it.
inline void texelQuads(const float* p, ptrdiff_t stride, I8 b, ptrdiff_t window_end, F8& p00, F8& p01, F8& p10,
                       F8& p11) {
  I8 rel;
  if (windowOffsets(b, window_end, 14, &rel)) {
    const float* w = p + _mm256_cvtsi256_si32(b.v);
    windowPairs(w, rel, p00, p01);
    windowPairs(w + stride, rel, p10, p11);
  } else {
    gatherPairs(p, b, p00, p01);
    gatherPairs(p + stride, b, p10, p11);
  }
}
}  // namespace

int undistortIntensityRow(const float* p, ptrdiff_t stride, const int32_t* base, const float* ax, const float* ay,
                          int u, int width, float* dst, ptrdiff_t window_end) {
  for (; u + 8 <= width; u += 8) {
    const I8 b = load8i(base + u);
    if (signBits(b) != 0) break;  // a negative index: outside the raw image
    const F8 fx = load8(ax + u), fy = load8(ay + u);
    F8 p00, p01, p10, p11;
    texelQuads(p, stride, b, window_end, p00, p01, p10, p11);
    store8(dst + u, lerp(lerp(p00, p01, fx), lerp(p10, p11, fx), fy));
  }
  return u;
}

int undistortDepthRow(const float* p, ptrdiff_t stride, const int32_t* base, const float* ax, const float* ay, int u,
                      int width, float* dst, size_t* valid, ptrdiff_t window_end) {
  const F8 tol = set1(0.02f), half = set1(0.5f);
  size_t n = 0;
  for (; u + 8 <= width; u += 8) {
    const I8 b = load8i(base + u);
    if (signBits(b) != 0) break;
    const F8 fx = load8(ax + u), fy = load8(ay + u);
    F8 a, bb, c, d;
    texelQuads(p, stride, b, window_end, a, bb, c, d);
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
                     const float* ay, int u, int width, float* dst_i, float* dst_z, size_t* valid,
                     ptrdiff_t window_end) {
  size_t n = 0;
  for (; u + 8 <= width; u += 8) {
    const I8 b = load8i(base + u);
    if (signBits(b) != 0) break;  // a negative index: outside the raw image
    const F8 fx = load8(ax + u), fy = load8(ay + u);
    F8 p00, p01, p10, p11, z00, z01, z10, z11, taken;
    I8 rel;
    if (windowOffsets(b, window_end, 22, &rel)) {
      const ptrdiff_t b0 = _mm256_cvtsi256_si32(b.v);
      windowPairs24(pi + b0, rel, p00, p01);
      windowPairs24(pi + b0 + stride, rel, p10, p11);
      windowPairs24(pz + b0, rel, z00, z01);
      windowPairs24(pz + b0 + stride, rel, z10, z11);
    } else {
      gatherPairs(pi, b, p00, p01);
      gatherPairs(pi + stride, b, p10, p11);
      gatherPairs(pz, b, z00, z01);
      gatherPairs(pz + stride, b, z10, z11);
    }
    store8(dst_i + u, lerp(lerp(p00, p01, fx), lerp(p10, p11, fx), fy));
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
