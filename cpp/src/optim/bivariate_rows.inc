// The passes of the bivariate t over whitened residual pairs (bivariate_kernels.hpp), written
// once and compiled twice: by residuals_joint.cpp for the build's baseline (kernels::generic)
// and by bivariate_avx2.cpp with -mavx2 -mfma (kernels::avx2). Plain loops over 16 float
// lanes, which vectorise; no fusion and no reassociation, so both sets give the same bits. No
// include guard: the includer defines DENSEVO_ROWS_NAMESPACE first and has included
// bivariate_kernels.hpp, simd.hpp, <stdint.h> and <string.h>. C code only (no std::).
#ifndef DENSEVO_ROWS_NAMESPACE
#error "define DENSEVO_ROWS_NAMESPACE before including bivariate_rows.inc"
#endif

namespace densevo {
namespace kernels {
namespace DENSEVO_ROWS_NAMESPACE {
namespace {

// The fast logarithm of robust.hpp, with internal linkage in this kernel set.
#include "densevo/robust/robust_losses.inc"

/// All bits set where z is not NaN (a pair with a depth row), else 0: integer operations on the
/// bits, which vectorise where a comparison of floats in a select may not.
inline int32_t definedMask(float z) {
  int32_t bits;
  memcpy(&bits, &z, sizeof(bits));
  return -static_cast<int32_t>((bits & 0x7fffffff) <= 0x7f800000);
}

/// x where the mask is set, y elsewhere (bit for bit).
inline float selectBits(int32_t mask, float x, float y) {
  int32_t bx, by;
  memcpy(&bx, &x, sizeof(bx));
  memcpy(&by, &y, sizeof(by));
  const int32_t r = (bx & mask) | (by & ~mask);
  float out;
  memcpy(&out, &r, sizeof(out));
  return out;
}

}  // namespace

void bivariateScalePass(const float* rI, const float* rZ, size_t n, float a, float b, float c, float nu, float num,
                        int two, double* out) {
  const int L = 16;
  const float all = two ? 0.f : 1.f;  // without `two` every pair counts
  double sii = 0, siz = 0, szz = 0, sw = 0;
  size_t i = 0;
  while (i < n) {
    // Blocks of at most 1024 pairs summed in float lanes, then in double.
    const size_t e = n < i + 1024 ? n : i + 1024;
    alignas(64) float lii[16] = {}, liz[16] = {}, lzz[16] = {}, lw[16] = {};
    for (; i + L <= e; i += L) {
      for (int l = 0; l < L; ++l) {
        const float x = rI[i + l], z = rZ[i + l];
        // Bit selects and a multiply by 0 or 1 (no branch around the division): it vectorises.
        const int32_t d = definedMask(z);
        const float y = selectBits(d, z, 0.f);
        const float keep = selectBits(d, 1.f, all);
        const float e1 = a * x + b * y, e2 = c * y;
        const float w = keep * (num / (nu + e1 * e1 + e2 * e2));
        lii[l] += w * x * x;
        liz[l] += w * x * y;
        lzz[l] += w * y * y;
        lw[l] += w;
      }
    }
    for (; i < e; ++i) {
      const float x = rI[i], z = rZ[i];
      const int32_t d = definedMask(z);
      const float y = selectBits(d, z, 0.f);
      const float keep = selectBits(d, 1.f, all);
      const float e1 = a * x + b * y, e2 = c * y;
      const float w = keep * (num / (nu + e1 * e1 + e2 * e2));
      lii[0] += w * x * x;
      liz[0] += w * x * y;
      lzz[0] += w * y * y;
      lw[0] += w;
    }
    for (int l = 0; l < L; ++l) {
      sii += lii[l];
      siz += liz[l];
      szz += lzz[l];
      sw += lw[l];
    }
  }
  out[0] = sii;
  out[1] = siz;
  out[2] = szz;
  out[3] = sw;
}

void bivariateLogSum(const float* rI, const float* rZ, size_t n, float a, float b, float c, float a1, float inv_nu,
                     double* out) {
  const int L = 16;
  alignas(64) float both[16] = {}, one[16] = {};
  size_t i = 0;
  for (; i + L <= n; i += L)
    for (int l = 0; l < L; ++l) {
      const float x = rI[i + l], z = rZ[i + l];
      // Without the depth row in use, a = a1 and b = c = 0: both sums are the same function.
      const int32_t d = definedMask(z);
      const float pair = selectBits(d, 1.f, 0.f);
      const float y = selectBits(d, z, 0.f);
      const float ai = selectBits(d, a, a1), bi = selectBits(d, b, 0.f);
      const float e1 = ai * x + bi * y, e2 = c * y;
      const float g = logAtLeastOne(1.f + (e1 * e1 + e2 * e2) * inv_nu);
      both[l] += pair * g;
      one[l] += (1.f - pair) * g;
    }
  double s2 = 0, s1 = 0;
  for (int l = 0; l < L; ++l) {
    s2 += both[l];
    s1 += one[l];
  }
  for (; i < n; ++i) {
    const float x = rI[i], z = rZ[i];
    const bool pair = z == z;
    const float y = pair ? z : 0.f;
    const float e1 = pair ? a * x + b * y : a1 * x, e2 = c * y;
    const float g = logAtLeastOne(1.f + (e1 * e1 + e2 * e2) * inv_nu);
    if (pair)
      s2 += g;
    else
      s1 += g;
  }
  out[0] = s2;
  out[1] = s1;
}

void bivariateWeigh(const float* rI, const float* rZ, const float* const* JI, const float* const* JZ, size_t m, float a,
                    float b, float c, float a1, float nu, float num, float num1, float tw, float* w,
                    float* wr1, float* wr2, float* G1, float* G2, size_t ld, float* w1) {
  alignas(64) float A[1024], B[1024];  // the whitening of each pair: (a, b), or (a1, 0) without a depth row
  for (size_t s = 0; s < m; s += 1024) {
    const size_t e = m < s + 1024 ? m : s + 1024;
    for (size_t i = s; i < e; ++i) {
      const float x = rI[i], z = rZ[i];
      // Without the depth row in use, a = a1, b = c = 0 and num = num1: one formula for all.
      const int32_t d = definedMask(z);
      const float y = selectBits(d, z, 0.f);
      const float ai = selectBits(d, a, a1), bi = selectBits(d, b, 0.f), numi = selectBits(d, num, num1);
      const float e1 = ai * x + bi * y, e2 = c * y;
      const float wi = tw * numi / (nu + e1 * e1 + e2 * e2);
      w[i] = wi;
      wr1[i] = wi * e1;
      wr2[i] = wi * e2;
      A[i - s] = ai;
      B[i - s] = bi;
    }
    if (w1) {
      // The first row as rows of a_i J'_i, J' = J_I + (b_i / a_i) J_Z, with weight w a_i^2 and
      // weighted residual w a_i e1: the same sums, in a form whose brightness rows are those of
      // K = (I1, 1) (accumulate_kernels.hpp).
      for (size_t i = s; i < e; ++i) {
        const float ai = A[i - s];
        w1[i] = w[i] * ai * ai;
        wr1[i] = wr1[i] * ai;
        B[i - s] = B[i - s] / ai;
        A[i - s] = 1.f;
      }
    }
    for (int k = 0; k < 6; ++k) {
      const float* __restrict ji = JI[k];
      const float* __restrict jz = JZ[k];
      float* __restrict g1 = G1 + k * ld;
      float* __restrict g2 = G2 + k * ld;
      for (size_t i = s; i < e; ++i) {
        g1[i] = A[i - s] * ji[i] + B[i - s] * jz[i];
        g2[i] = c * jz[i];
      }
    }
  }
}

}  // namespace DENSEVO_ROWS_NAMESPACE
}  // namespace kernels
}  // namespace densevo
