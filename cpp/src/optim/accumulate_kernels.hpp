/// @file accumulate_kernels.hpp
/// Signature of the dispatched kernel of accumulate.cpp (raw pointers and C types only:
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

namespace generic {
void accumulateLanes(const float* w, const float* wr, const float* const* J, size_t n, float* acc);
}  // namespace generic
namespace avx2 {
void accumulateLanes(const float* w, const float* wr, const float* const* J, size_t n, float* acc);
}  // namespace avx2

}  // namespace kernels
}  // namespace densevo
