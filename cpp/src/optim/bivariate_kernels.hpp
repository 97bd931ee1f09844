/// @file bivariate_kernels.hpp
/// Signatures of the dispatched kernels of residuals_joint.cpp, the passes of the bivariate t
/// over the whitened pairs e1 = a r_I + b r_Z, e2 = c r_Z (raw pointers and C types only:
/// included by bivariate_avx2.cpp, see simd/simd.hpp). Written once in bivariate_rows.inc as
/// plain loops of float multiplies, adds and divides (no fusion: the build turns contraction
/// off), which both kernel sets vectorise to the same bits.
#pragma once

#include <stddef.h>

namespace densevo {
namespace kernels {

/// The pairs without a depth row hold r_Z = NaN (residuals_joint.hpp) and are whitened by their
/// marginal, e1 = a1 r_I, e2 = 0, with num1 = nu + 1 in the weight. Without the depth row in use
/// (`two` false: a = a1, b = c = 0, num = num1, the photometric row alone) the two formulas are
/// the same, and only the scale pass needs to know it: it then counts every pair.

/// The scale pass (residuals_joint.hpp, bivariateScalePass) over the pairs with a depth row (all
/// without `two`), w = num / (nu + e1^2 + e2^2): out[0..3] = sums of w r_I^2, w r_I r_Z, w r_Z^2
/// and w, summed in 16 float lanes per block of 1024 pairs and then in double.
using BivariateScalePassFn = void (*)(const float* rI, const float* rZ, size_t n, float a, float b, float c, float nu,
                                      float num, int two, double* out);

/// Sums over the n pairs of log(1 + |e|^2 inv_nu) (the fast logarithm of robust_losses.inc), in
/// 16 float lanes and then in double, the tail in double: out[0] over the pairs with a depth row,
/// out[1] over the others.
using BivariateLogSumFn = void (*)(const float* rI, const float* rZ, size_t n, float a, float b, float c, float a1,
                                   float inv_nu, double* out);

/// The weights and whitened rows of a block of m pairs: w[i] = tw num / (nu + e1^2 + e2^2)
/// (num1 without a depth row), wr1[i] = w[i] e1, wr2[i] = w[i] e2, and the whitened Jacobian
/// columns G1[k][i] = a JI[k][i] + b JZ[k][i] (a1 JI[k][i] without a depth row), G2[k][i] =
/// c JZ[k][i] (G1 and G2: 6 arrays of ld floats each; JZ is 0 where the depth row is missing).
/// With w1 (for the brightness rows), the first row in the scaled form w1[i] = w[i] a_i^2,
/// wr1[i] = w[i] a_i e1, G1[k][i] = JI[k][i] + (b_i / a_i) JZ[k][i], which has the same normal
/// equations.
using BivariateWeighFn = void (*)(const float* rI, const float* rZ, const float* const* JI, const float* const* JZ,
                                  size_t m, float a, float b, float c, float a1, float nu, float num, float num1,
                                  float tw, float* w, float* wr1, float* wr2, float* G1, float* G2, size_t ld,
                                  float* w1);

// The same three kernels in both kernel sets (bivariate_rows.inc compiled twice).
#define DENSEVO_BIVARIATE_KERNELS                                                                               \
  void bivariateScalePass(const float* rI, const float* rZ, size_t n, float a, float b, float c, float nu,      \
                          float num, int two, double* out);                                                     \
  void bivariateLogSum(const float* rI, const float* rZ, size_t n, float a, float b, float c, float a1,        \
                       float inv_nu, double* out);                                                              \
  void bivariateWeigh(const float* rI, const float* rZ, const float* const* JI, const float* const* JZ, size_t m, \
                      float a, float b, float c, float a1, float nu, float num, float num1, float tw, float* w, \
                      float* wr1, float* wr2, float* G1, float* G2, size_t ld, float* w1);
namespace generic {
DENSEVO_BIVARIATE_KERNELS
}  // namespace generic
namespace avx2 {
DENSEVO_BIVARIATE_KERNELS
}  // namespace avx2
#undef DENSEVO_BIVARIATE_KERNELS

}  // namespace kernels
}  // namespace densevo
