/// @file accumulate_kernels.hpp
/// Signatures of the dispatched kernels of accumulate.cpp (raw pointers and C types only:
/// included by accumulate_avx2.cpp, see simd/simd.hpp).
#pragma once

#include <stddef.h>

namespace densevo {
namespace kernels {

/// Lane sums of the weighted normal equations over the first n residuals of a block (n a
/// multiple of 16): for every lane l of 16, acc[16 k + l] is the sum over the residuals i = l
/// (mod 16) of w[i] J_a[i] J_c[i] for the packed upper-triangle entry k of (a, c) (k < 21,
/// row by row), and of wr[i] J_a[i] for k = 21 + a. Each lane sums its products in residual
/// order, as float multiplies and adds (no fusion), so both kernel sets give the same bits.
/// w, wr: weights and weighted residuals; J[0..5]: the Jacobian columns; acc: 27 x 16 floats.
/// Written once in accumulate_rows.inc.
using AccumulateLanesFn = void (*)(const float* w, const float* wr, const float* const* J, size_t n, float* acc);

/// Lane sums of the brightness rows of the normal equations (normal_equations.hpp) over the
/// first n residuals of a block (n a multiple of 16), with K_i = (i1[i], 1): for every lane l
/// of 16, acc[16 k + l] sums, over the residuals i = l (mod 16) in residual order, for
/// k = 0..16: w i1 J_0..5, w i1 i1, w i1, wr i1, then w J_0..5, w, wr (the order of
/// NormalEquations::addBrightnessPacked). Float multiplies and adds, no fusion. acc: 17 x 16
/// floats. Written once in accumulate_rows.inc.
using AccumulateBrightnessLanesFn = void (*)(const float* w, const float* wr, const float* const* J, const float* i1,
                                             size_t n, float* acc);

/// The IRLS weights and the robust cost of the first n residuals of a block (n a multiple of
/// 16): with u = r[i] inv, w[i] = weight(u) scale and wr[i] = w[i] r[i], and cost[l] is
/// incremented by rho(u) for the residuals i = l (mod 16), in residual order. type is the
/// WeightFunction (robust.hpp) as an int, param its parameter; the loss kernels are those of
/// robust_losses.inc, so both kernel sets give the same bits (no fusion). Written once in
/// accumulate_rows.inc.
using WeighResidualsFn = void (*)(int type, float param, const float* r, size_t n, float inv, float scale, float* w,
                                  float* wr, float* cost);

namespace generic {
void accumulateLanes(const float* w, const float* wr, const float* const* J, size_t n, float* acc);
void accumulateBrightnessLanes(const float* w, const float* wr, const float* const* J, const float* i1, size_t n,
                               float* acc);
void weighResiduals(int type, float param, const float* r, size_t n, float inv, float scale, float* w, float* wr,
                    float* cost);
}  // namespace generic
namespace avx2 {
void accumulateLanes(const float* w, const float* wr, const float* const* J, size_t n, float* acc);
void accumulateBrightnessLanes(const float* w, const float* wr, const float* const* J, const float* i1, size_t n,
                               float* acc);
void weighResiduals(int type, float param, const float* r, size_t n, float inv, float scale, float* w, float* wr,
                    float* cost);
}  // namespace avx2

}  // namespace kernels
}  // namespace densevo
