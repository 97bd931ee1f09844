/// @file residuals_kernels.hpp
/// Signature of the dispatched kernel of residuals.cpp (raw pointers and C types only:
/// included by residuals_avx2.cpp, see simd/simd.hpp).
#pragma once

#include <stddef.h>

namespace densevo {
namespace kernels {

/// Bilinear lookups in an image of Texel4 (4 floats per texel, `stride` texels per row) at
/// (U[i], V[i]) for i = idx[k] (i = k when idx is null), k in [0, m); every lookup inside the
/// image (0 <= x < width - 1, 0 <= y < height - 1). Writes channel 0 to S0[k] and channels 1
/// and 2 times fx and fy to SU[k] and SV[k]. Per channel, with T00, T01 the texels of the upper
/// row and T10, T11 of the lower one and (ax, ay) the fractional position:
///   top = ((1 - ax) T00, ax T01), mix = top + ay (bottom - top), value = mix.lo + mix.hi,
/// with one rounding for ay (bottom - top) + top where FMA is used (AVX2), two otherwise.
using SampleTexelsFn = void (*)(const float* texels, ptrdiff_t stride, const float* U, const float* V,
                                const int* idx, int m, float fx, float fy, float* S0, float* SU, float* SV);

namespace avx2 {
void sampleTexels(const float* texels, ptrdiff_t stride, const float* U, const float* V, const int* idx, int m,
                  float fx, float fy, float* S0, float* SU, float* SV);
}  // namespace avx2

}  // namespace kernels
}  // namespace densevo
