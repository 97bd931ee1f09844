/// @file scale_kernels.hpp
/// Signature of the dispatched kernel of robust.cpp (raw pointers and C types only: included
/// by scale_avx2.cpp, see simd/simd.hpp).
#pragma once

#include <stddef.h>

namespace densevo {
namespace kernels {

/// One pass of the Student-t scale iteration over r[0..n): the sum of u^2 / (nu + u^2) with
/// u = r[i] inv_sigma and u^2 capped at 1e30, each term formed in float and summed in double
/// in 8 lanes (lane j the residuals i = j mod 8 of the whole groups of eight, in order), the
/// lanes combined as ((0 + 4) + (1 + 5)) + ((2 + 6) + (3 + 7)) and the tail added last. The
/// same operations in both kernel sets (the same bits). Written once in scale_rows.inc.
using StudentTPassFn = double (*)(const float* r, size_t n, float inv_sigma, float nu);

namespace generic {
double studentTPass(const float* r, size_t n, float inv_sigma, float nu);
}  // namespace generic
namespace avx2 {
double studentTPass(const float* r, size_t n, float inv_sigma, float nu);
}  // namespace avx2

}  // namespace kernels
}  // namespace densevo
