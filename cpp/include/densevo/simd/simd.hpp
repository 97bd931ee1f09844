/// @file simd.hpp
/// Every vector type and intrinsic the core uses, behind one small interface: 8 float lanes
/// (F8), 8 int32 lanes (I8), 4 float lanes (F4), with an AVX2/FMA implementation where the
/// translation unit is compiled with -mavx2 -mfma and a scalar one (plain arrays, loops over the
/// lanes) everywhere else, so that any C++17 compiler builds the fallback. Also the portable
/// scalar helpers (popcount) that replace compiler built-ins.
///
/// Rules, because the AVX2 translation units (*_avx2.cpp) include this header:
/// - C headers only, no templates and nothing from std:: that could be instantiated;
/// - every function has internal linkage (an unnamed namespace inside a namespace named after
///   the instruction set), so that no AVX2 instruction can reach the rest of the program through
///   a weak (COMDAT) symbol the linker picks for everyone (see docs/architecture.md, "SIMD
///   kernels"). The build checks the AVX2 objects for weak symbols (scripts/check_avx2_objects.cmake).
///
/// The operations are the IEEE single-precision ones of the instructions (no reassociation):
/// a kernel written with them gives the same bits on both implementations, except fmadd, which
/// rounds once with FMA and twice in the fallback.
#pragma once

#include <stdint.h>
#include <string.h>

#if defined(__AVX2__) && defined(__FMA__)
#include <immintrin.h>
#define DENSEVO_SIMD_HAVE_AVX2 1
#define DENSEVO_SIMD_ISA avx2
#else
#define DENSEVO_SIMD_HAVE_AVX2 0
#define DENSEVO_SIMD_ISA generic
#endif

namespace densevo {
namespace simd {
namespace DENSEVO_SIMD_ISA {
namespace {

/// Number of set bits (portable; compiles to popcnt where the target has it).
inline int popcount32(uint32_t x) {
  x = x - ((x >> 1) & 0x55555555u);
  x = (x & 0x33333333u) + ((x >> 2) & 0x33333333u);
  x = (x + (x >> 4)) & 0x0F0F0F0Fu;
  return static_cast<int>((x * 0x01010101u) >> 24);
}

/// The float with bit pattern u.
inline float floatFromBits(uint32_t u) {
  float x;
  memcpy(&x, &u, sizeof(x));
  return x;
}
inline float infinity() { return floatFromBits(0x7F800000u); }
inline float quietNaN() { return floatFromBits(0x7FC00000u); }

#if DENSEVO_SIMD_HAVE_AVX2

struct F8 {
  __m256 v;
};
struct I8 {
  __m256i v;
};
struct F4 {
  __m128 v;
};

inline F8 load8(const float* p) { return {_mm256_loadu_ps(p)}; }
inline void store8(float* p, F8 a) { _mm256_storeu_ps(p, a.v); }
inline I8 load8i(const int32_t* p) { return {_mm256_loadu_si256(reinterpret_cast<const __m256i*>(p))}; }
inline void store8i(int32_t* p, I8 a) { _mm256_storeu_si256(reinterpret_cast<__m256i*>(p), a.v); }
inline F8 set1(float x) { return {_mm256_set1_ps(x)}; }
inline I8 set1i(int32_t x) { return {_mm256_set1_epi32(x)}; }
/// (x, x+1, ..., x+7).
inline I8 iota8(int32_t x) { return {_mm256_add_epi32(_mm256_set1_epi32(x), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7))}; }
inline F8 add(F8 a, F8 b) { return {_mm256_add_ps(a.v, b.v)}; }
inline F8 sub(F8 a, F8 b) { return {_mm256_sub_ps(a.v, b.v)}; }
inline F8 mul(F8 a, F8 b) { return {_mm256_mul_ps(a.v, b.v)}; }
inline F8 div(F8 a, F8 b) { return {_mm256_div_ps(a.v, b.v)}; }
/// a < b ? a : b (minps: the second operand when either is NaN); max likewise.
inline F8 min(F8 a, F8 b) { return {_mm256_min_ps(a.v, b.v)}; }
inline F8 max(F8 a, F8 b) { return {_mm256_max_ps(a.v, b.v)}; }
/// a * b + c.
inline F8 fmadd(F8 a, F8 b, F8 c) { return {_mm256_fmadd_ps(a.v, b.v, c.v)}; }
// Comparisons return all-ones (true) or all-zeros lanes, as F8 bit patterns.
inline F8 cmpOrdered(F8 a, F8 b) { return {_mm256_cmp_ps(a.v, b.v, _CMP_ORD_Q)}; }
inline F8 cmpLe(F8 a, F8 b) { return {_mm256_cmp_ps(a.v, b.v, _CMP_LE_OQ)}; }
inline F8 cmpGe(F8 a, F8 b) { return {_mm256_cmp_ps(a.v, b.v, _CMP_GE_OQ)}; }
inline F8 bitAnd(F8 a, F8 b) { return {_mm256_and_ps(a.v, b.v)}; }
/// mask ? b : a per lane (the mask's sign bit decides).
inline F8 select(F8 mask, F8 a, F8 b) { return {_mm256_blendv_ps(a.v, b.v, mask.v)}; }
/// The sign bits of the lanes as an 8-bit number (lane 0 = bit 0).
inline int signBits(F8 a) { return _mm256_movemask_ps(a.v); }
inline int signBits(I8 a) { return _mm256_movemask_ps(_mm256_castsi256_ps(a.v)); }
/// p[idx[k]] per lane (idx >= 0).
inline F8 gather(const float* p, I8 idx) { return {_mm256_i32gather_ps(p, idx.v, 4)}; }
/// first = (p[idx_0], ..., p[idx_7]), second = (p[idx_0 + 1], ..., p[idx_7 + 1]): two gathers
/// of 4 adjacent pairs (8 bytes each) instead of two gathers of 8 floats (half the elements,
/// which is what a gather costs on AMD's cores), then the pairs split.
inline void gatherPairs(const float* p, I8 idx, F8& first, F8& second) {
  // The masked form with every lane on: the plain one leaves GCC warning about its undefined
  // pass-through operand.
  const double* q = reinterpret_cast<const double*>(p);
  const __m256d zero = _mm256_setzero_pd(), all = _mm256_castsi256_pd(_mm256_set1_epi64x(-1));
  const __m256 lo = _mm256_castpd_ps(_mm256_mask_i32gather_pd(zero, q, _mm256_castsi256_si128(idx.v), all, 4));
  const __m256 hi = _mm256_castpd_ps(_mm256_mask_i32gather_pd(zero, q, _mm256_extracti128_si256(idx.v, 1), all, 4));
  first.v = _mm256_castpd_ps(_mm256_permute4x64_pd(_mm256_castps_pd(_mm256_shuffle_ps(lo, hi, 0x88)), 0xD8));
  second.v = _mm256_castpd_ps(_mm256_permute4x64_pd(_mm256_castps_pd(_mm256_shuffle_ps(lo, hi, 0xDD)), 0xD8));
}
/// Lane k of the result is lane perm[k] of a.
inline F8 permute(F8 a, I8 perm) { return {_mm256_permutevar8x32_ps(a.v, perm.v)}; }
inline I8 permute(I8 a, I8 perm) { return {_mm256_permutevar8x32_epi32(a.v, perm.v)}; }
inline F8 toFloat(I8 a) { return {_mm256_cvtepi32_ps(a.v)}; }
inline I8 asInt(F8 a) { return {_mm256_castps_si256(a.v)}; }
inline F8 asFloat(I8 a) { return {_mm256_castsi256_ps(a.v)}; }
inline I8 add(I8 a, I8 b) { return {_mm256_add_epi32(a.v, b.v)}; }
inline I8 sub(I8 a, I8 b) { return {_mm256_sub_epi32(a.v, b.v)}; }
inline I8 cmpGt(I8 a, I8 b) { return {_mm256_cmpgt_epi32(a.v, b.v)}; }
/// Eight bytes zero-extended to int32 lanes (byte k -> lane k).
inline I8 widenBytes(uint64_t bytes) { return {_mm256_cvtepu8_epi32(_mm_cvtsi64_si128(static_cast<long long>(bytes)))}; }
/// Bit k set when byte k of the eight is non-zero (bytes < 128, as 0/1 masks are).
inline unsigned nonZeroBytes(uint64_t bytes) {
  const __m128i set = _mm_cmpgt_epi8(_mm_cvtsi64_si128(static_cast<long long>(bytes)), _mm_setzero_si128());
  return static_cast<unsigned>(_mm_movemask_epi8(set)) & 0xFFu;
}
/// Even and odd lanes of the 16 floats at p: (p0, p2, ..., p14) and (p1, p3, ..., p15).
inline void deinterleave(const float* p, F8& even, F8& odd) {
  const __m256 a = _mm256_loadu_ps(p), b = _mm256_loadu_ps(p + 8);
  even.v = _mm256_castpd_ps(_mm256_permute4x64_pd(_mm256_castps_pd(_mm256_shuffle_ps(a, b, 0x88)), 0xD8));
  odd.v = _mm256_castpd_ps(_mm256_permute4x64_pd(_mm256_castps_pd(_mm256_shuffle_ps(a, b, 0xDD)), 0xD8));
}
/// (x, x, x, x, y, y, y, y).
inline F8 halves(float x, float y) {
  return {_mm256_insertf128_ps(_mm256_castps128_ps256(_mm_set1_ps(x)), _mm_set1_ps(y), 1)};
}
/// Lanes 0-3 plus lanes 4-7.
inline F4 addHalves(F8 a) { return {_mm_add_ps(_mm256_castps256_ps128(a.v), _mm256_extractf128_ps(a.v, 1))}; }
inline void store4(float* p, F4 a) { _mm_storeu_ps(p, a.v); }
/// The eight columns of the 6 x 8 matrix with rows a[0..5], each padded with two zeros:
/// col[k] = (a[0] lane k, ..., a[5] lane k, 0, 0). Moves only (the same bits either way).
inline void transpose6x8(const F8* a, F8* col) {
  // Interleave pairs of rows, then pairs of pairs (two zero rows added), then the 128-bit halves.
  const __m256 zero = _mm256_setzero_ps();
  const __m256 t0 = _mm256_unpacklo_ps(a[0].v, a[1].v), t1 = _mm256_unpackhi_ps(a[0].v, a[1].v);
  const __m256 t2 = _mm256_unpacklo_ps(a[2].v, a[3].v), t3 = _mm256_unpackhi_ps(a[2].v, a[3].v);
  const __m256 t4 = _mm256_unpacklo_ps(a[4].v, a[5].v), t5 = _mm256_unpackhi_ps(a[4].v, a[5].v);
  const __m256 u0 = _mm256_shuffle_ps(t0, t2, 0x44), u1 = _mm256_shuffle_ps(t0, t2, 0xEE);
  const __m256 u2 = _mm256_shuffle_ps(t1, t3, 0x44), u3 = _mm256_shuffle_ps(t1, t3, 0xEE);
  const __m256 u4 = _mm256_shuffle_ps(t4, zero, 0x44), u5 = _mm256_shuffle_ps(t4, zero, 0xEE);
  const __m256 u6 = _mm256_shuffle_ps(t5, zero, 0x44), u7 = _mm256_shuffle_ps(t5, zero, 0xEE);
  col[0].v = _mm256_permute2f128_ps(u0, u4, 0x20);
  col[1].v = _mm256_permute2f128_ps(u1, u5, 0x20);
  col[2].v = _mm256_permute2f128_ps(u2, u6, 0x20);
  col[3].v = _mm256_permute2f128_ps(u3, u7, 0x20);
  col[4].v = _mm256_permute2f128_ps(u0, u4, 0x31);
  col[5].v = _mm256_permute2f128_ps(u1, u5, 0x31);
  col[6].v = _mm256_permute2f128_ps(u2, u6, 0x31);
  col[7].v = _mm256_permute2f128_ps(u3, u7, 0x31);
}
/// Stores the 32 floats (a0, b0, c0, d0, a1, b1, c1, d1, ..., a7, b7, c7, d7) at p: eight
/// 4-float records from four vectors of fields. Moves only.
inline void storeInterleaved4(float* p, F8 a, F8 b, F8 c, F8 d) {
  const __m256 t0 = _mm256_unpacklo_ps(a.v, b.v), t1 = _mm256_unpackhi_ps(a.v, b.v);  // a0 b0 a1 b1 | a4 b4 a5 b5
  const __m256 t2 = _mm256_unpacklo_ps(c.v, d.v), t3 = _mm256_unpackhi_ps(c.v, d.v);
  const __m256 r0 = _mm256_shuffle_ps(t0, t2, 0x44), r1 = _mm256_shuffle_ps(t0, t2, 0xEE);  // records 0 | 4, 1 | 5
  const __m256 r2 = _mm256_shuffle_ps(t1, t3, 0x44), r3 = _mm256_shuffle_ps(t1, t3, 0xEE);  // records 2 | 6, 3 | 7
  _mm256_storeu_ps(p, _mm256_permute2f128_ps(r0, r1, 0x20));
  _mm256_storeu_ps(p + 8, _mm256_permute2f128_ps(r2, r3, 0x20));
  _mm256_storeu_ps(p + 16, _mm256_permute2f128_ps(r0, r1, 0x31));
  _mm256_storeu_ps(p + 24, _mm256_permute2f128_ps(r2, r3, 0x31));
}

#else  // scalar fallback: the same operations lane by lane

struct F8 {
  float v[8];
};
struct I8 {
  int32_t v[8];
};
struct F4 {
  float v[4];
};

inline uint32_t bitsOf(float x) {
  uint32_t u;
  memcpy(&u, &x, sizeof(u));
  return u;
}
inline float floatOf(uint32_t u) { return floatFromBits(u); }
inline float maskOf(bool b) { return floatOf(b ? 0xFFFFFFFFu : 0u); }

inline F8 load8(const float* p) {
  F8 r;
  memcpy(r.v, p, sizeof(r.v));
  return r;
}
inline void store8(float* p, F8 a) { memcpy(p, a.v, sizeof(a.v)); }
inline I8 load8i(const int32_t* p) {
  I8 r;
  memcpy(r.v, p, sizeof(r.v));
  return r;
}
inline void store8i(int32_t* p, I8 a) { memcpy(p, a.v, sizeof(a.v)); }
inline F8 set1(float x) {
  F8 r;
  for (int k = 0; k < 8; ++k) r.v[k] = x;
  return r;
}
inline I8 set1i(int32_t x) {
  I8 r;
  for (int k = 0; k < 8; ++k) r.v[k] = x;
  return r;
}
inline I8 iota8(int32_t x) {
  I8 r;
  for (int k = 0; k < 8; ++k) r.v[k] = x + k;
  return r;
}
#define DENSEVO_SIMD_LANEWISE(name, T, expr) \
  inline T name(T a, T b) {                  \
    T r;                                     \
    for (int k = 0; k < 8; ++k) r.v[k] = (expr); \
    return r;                                \
  }
DENSEVO_SIMD_LANEWISE(add, F8, a.v[k] + b.v[k])
DENSEVO_SIMD_LANEWISE(sub, F8, a.v[k] - b.v[k])
DENSEVO_SIMD_LANEWISE(mul, F8, a.v[k] * b.v[k])
DENSEVO_SIMD_LANEWISE(div, F8, a.v[k] / b.v[k])
DENSEVO_SIMD_LANEWISE(min, F8, a.v[k] < b.v[k] ? a.v[k] : b.v[k])
DENSEVO_SIMD_LANEWISE(max, F8, a.v[k] > b.v[k] ? a.v[k] : b.v[k])
DENSEVO_SIMD_LANEWISE(cmpOrdered, F8, maskOf(a.v[k] == a.v[k] && b.v[k] == b.v[k]))
DENSEVO_SIMD_LANEWISE(cmpLe, F8, maskOf(a.v[k] <= b.v[k]))
DENSEVO_SIMD_LANEWISE(cmpGe, F8, maskOf(a.v[k] >= b.v[k]))
DENSEVO_SIMD_LANEWISE(bitAnd, F8, floatOf(bitsOf(a.v[k]) & bitsOf(b.v[k])))
DENSEVO_SIMD_LANEWISE(add, I8, static_cast<int32_t>(static_cast<uint32_t>(a.v[k]) + static_cast<uint32_t>(b.v[k])))
DENSEVO_SIMD_LANEWISE(sub, I8, static_cast<int32_t>(static_cast<uint32_t>(a.v[k]) - static_cast<uint32_t>(b.v[k])))
DENSEVO_SIMD_LANEWISE(cmpGt, I8, a.v[k] > b.v[k] ? -1 : 0)
#undef DENSEVO_SIMD_LANEWISE
inline F8 fmadd(F8 a, F8 b, F8 c) {
  F8 r;
  for (int k = 0; k < 8; ++k) r.v[k] = a.v[k] * b.v[k] + c.v[k];
  return r;
}
inline F8 select(F8 mask, F8 a, F8 b) {
  F8 r;
  for (int k = 0; k < 8; ++k) r.v[k] = (bitsOf(mask.v[k]) >> 31) ? b.v[k] : a.v[k];
  return r;
}
inline int signBits(F8 a) {
  int m = 0;
  for (int k = 0; k < 8; ++k) m |= static_cast<int>(bitsOf(a.v[k]) >> 31) << k;
  return m;
}
inline int signBits(I8 a) {
  int m = 0;
  for (int k = 0; k < 8; ++k) m |= (a.v[k] < 0 ? 1 : 0) << k;
  return m;
}
inline F8 gather(const float* p, I8 idx) {
  F8 r;
  for (int k = 0; k < 8; ++k) r.v[k] = p[idx.v[k]];
  return r;
}
inline void gatherPairs(const float* p, I8 idx, F8& first, F8& second) {
  for (int k = 0; k < 8; ++k) {
    first.v[k] = p[idx.v[k]];
    second.v[k] = p[idx.v[k] + 1];
  }
}
inline F8 permute(F8 a, I8 perm) {
  F8 r;
  for (int k = 0; k < 8; ++k) r.v[k] = a.v[perm.v[k] & 7];
  return r;
}
inline I8 permute(I8 a, I8 perm) {
  I8 r;
  for (int k = 0; k < 8; ++k) r.v[k] = a.v[perm.v[k] & 7];
  return r;
}
inline F8 toFloat(I8 a) {
  F8 r;
  for (int k = 0; k < 8; ++k) r.v[k] = static_cast<float>(a.v[k]);
  return r;
}
inline I8 asInt(F8 a) {
  I8 r;
  memcpy(r.v, a.v, sizeof(r.v));
  return r;
}
inline F8 asFloat(I8 a) {
  F8 r;
  memcpy(r.v, a.v, sizeof(r.v));
  return r;
}
inline I8 widenBytes(uint64_t bytes) {
  I8 r;
  for (int k = 0; k < 8; ++k) r.v[k] = static_cast<int32_t>((bytes >> (8 * k)) & 0xFFu);
  return r;
}
inline unsigned nonZeroBytes(uint64_t bytes) {
  unsigned m = 0;
  for (int k = 0; k < 8; ++k) m |= (((bytes >> (8 * k)) & 0xFFu) != 0 ? 1u : 0u) << k;
  return m;
}
inline void deinterleave(const float* p, F8& even, F8& odd) {
  for (int k = 0; k < 8; ++k) {
    even.v[k] = p[2 * k];
    odd.v[k] = p[2 * k + 1];
  }
}
inline F8 halves(float x, float y) {
  F8 r;
  for (int k = 0; k < 4; ++k) {
    r.v[k] = x;
    r.v[k + 4] = y;
  }
  return r;
}
inline F4 addHalves(F8 a) {
  F4 r;
  for (int k = 0; k < 4; ++k) r.v[k] = a.v[k] + a.v[k + 4];
  return r;
}
inline void store4(float* p, F4 a) { memcpy(p, a.v, sizeof(a.v)); }
inline void transpose6x8(const F8* a, F8* col) {
  for (int k = 0; k < 8; ++k) {
    for (int r = 0; r < 6; ++r) col[k].v[r] = a[r].v[k];
    col[k].v[6] = col[k].v[7] = 0.f;
  }
}
inline void storeInterleaved4(float* p, F8 a, F8 b, F8 c, F8 d) {
  for (int k = 0; k < 8; ++k) {
    p[4 * k] = a.v[k];
    p[4 * k + 1] = b.v[k];
    p[4 * k + 2] = c.v[k];
    p[4 * k + 3] = d.v[k];
  }
}

#endif

}  // namespace
}  // namespace DENSEVO_SIMD_ISA
}  // namespace simd
}  // namespace densevo
