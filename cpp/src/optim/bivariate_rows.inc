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

}  // namespace

void bivariateScalePass(const float* rI, const float* rZ, size_t n, float a, float b, float c, float nu, float num,
                        double* out) {
  const int L = 16;
  double sii = 0, siz = 0, szz = 0, sw = 0;
  size_t i = 0;
  while (i < n) {
    // Blocks of at most 1024 pairs summed in float lanes, then in double.
    const size_t e = n < i + 1024 ? n : i + 1024;
    alignas(64) float lii[16] = {}, liz[16] = {}, lzz[16] = {}, lw[16] = {};
    for (; i + L <= e; i += L) {
      for (int l = 0; l < L; ++l) {
        const float x = rI[i + l], y = rZ[i + l];
        const float e1 = a * x + b * y, e2 = c * y;
        const float w = num / (nu + e1 * e1 + e2 * e2);
        lii[l] += w * x * x;
        liz[l] += w * x * y;
        lzz[l] += w * y * y;
        lw[l] += w;
      }
    }
    for (; i < e; ++i) {
      const float x = rI[i], y = rZ[i];
      const float e1 = a * x + b * y, e2 = c * y;
      const float w = num / (nu + e1 * e1 + e2 * e2);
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

double bivariateLogSum(const float* rI, const float* rZ, size_t n, float a, float b, float c, float inv_nu) {
  const int L = 16;
  alignas(64) float lanes[16] = {};
  size_t i = 0;
  for (; i + L <= n; i += L)
    for (int l = 0; l < L; ++l) {
      const float x = rI[i + l], y = rZ[i + l];
      const float e1 = a * x + b * y, e2 = c * y;
      lanes[l] += logAtLeastOne(1.f + (e1 * e1 + e2 * e2) * inv_nu);
    }
  double s = 0;
  for (int l = 0; l < L; ++l) s += lanes[l];
  for (; i < n; ++i) {
    const float x = rI[i], y = rZ[i];
    const float e1 = a * x + b * y, e2 = c * y;
    s += logAtLeastOne(1.f + (e1 * e1 + e2 * e2) * inv_nu);
  }
  return s;
}

void bivariateWeigh(const float* rI, const float* rZ, const float* const* JI, const float* const* JZ, size_t m, float a,
                    float b, float c, float nu, float num, float tw, float* w, float* wr1, float* wr2, float* G1,
                    float* G2, size_t ld) {
  for (size_t i = 0; i < m; ++i) {
    const float e1 = a * rI[i] + b * rZ[i], e2 = c * rZ[i];
    const float wi = tw * num / (nu + e1 * e1 + e2 * e2);
    w[i] = wi;
    wr1[i] = wi * e1;
    wr2[i] = wi * e2;
  }
  for (int k = 0; k < 6; ++k) {
    const float* __restrict ji = JI[k];
    const float* __restrict jz = JZ[k];
    float* __restrict g1 = G1 + k * ld;
    float* __restrict g2 = G2 + k * ld;
    for (size_t i = 0; i < m; ++i) {
      g1[i] = a * ji[i] + b * jz[i];
      g2[i] = c * jz[i];
    }
  }
}

}  // namespace DENSEVO_ROWS_NAMESPACE
}  // namespace kernels
}  // namespace densevo
