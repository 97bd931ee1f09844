/// @file pyramid_kernels.hpp
/// Signatures of the dispatched row kernels of pyramid.cpp (raw pointers and C types only:
/// included by pyramid_avx2.cpp, see simd/simd.hpp). Each processes a row from column u on in
/// groups of 8 pixels and returns the column where it stopped; the caller's scalar loop (the
/// generic path) does the rest, and the results are bit-identical to it.
#pragma once

#include <stddef.h>
#include <stdint.h>

namespace densevo {
namespace kernels {

/// Undistorted intensity of row pixels [u, width) of a map row (base, ax, ay: the map's row)
/// from the packed raw image raw (row stride `stride`) into dst; stops at a group with a pixel
/// outside the raw image (base < 0).
using UndistortIntensityRowFn = int (*)(const float* raw, ptrdiff_t stride, const int32_t* base, const float* ax,
                                        const float* ay, int u, int width, float* dst);
/// Undistorted depth likewise (the 2 % rule of undistortDepthPixel); adds the number of valid
/// (non-NaN) depths written to *valid.
using UndistortDepthRowFn = int (*)(const float* raw, ptrdiff_t stride, const int32_t* base, const float* ax,
                                    const float* ay, int u, int width, float* dst, size_t* valid);
/// Outputs [0, n) of downsampleDepthRow (n <= w, a multiple of 8) from input rows r0, r1;
/// returns n.
using DownsampleDepthRowFn = int (*)(const float* r0, const float* r1, float* dst, int w);

namespace avx2 {
int undistortIntensityRow(const float* raw, ptrdiff_t stride, const int32_t* base, const float* ax, const float* ay,
                          int u, int width, float* dst);
int undistortDepthRow(const float* raw, ptrdiff_t stride, const int32_t* base, const float* ax, const float* ay,
                      int u, int width, float* dst, size_t* valid);
int downsampleDepthRow(const float* r0, const float* r1, float* dst, int w);
}  // namespace avx2

}  // namespace kernels
}  // namespace densevo
