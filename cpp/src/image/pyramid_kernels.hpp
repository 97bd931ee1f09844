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
/// outside the raw image (base < 0). `window_end`: the largest base b0 for which the 16 floats
/// from raw + b0 and from raw + b0 + stride lie inside the raw image (a group whose bases all
/// lie within b0..b0 + 14 for such a b0 reads them with two loads per row instead of gathers).
using UndistortIntensityRowFn = int (*)(const float* raw, ptrdiff_t stride, const int32_t* base, const float* ax,
                                        const float* ay, int u, int width, float* dst, ptrdiff_t window_end);
/// Undistorted depth likewise (the 2 % rule of undistortDepthPixel); adds the number of valid
/// (non-NaN) depths written to *valid.
using UndistortDepthRowFn = int (*)(const float* raw, ptrdiff_t stride, const int32_t* base, const float* ax,
                                    const float* ay, int u, int width, float* dst, size_t* valid,
                                    ptrdiff_t window_end);
/// Outputs [0, n) of downsampleDepthRow (n <= w, a multiple of 8) from input rows r0, r1;
/// returns n.
using DownsampleDepthRowFn = int (*)(const float* r0, const float* r1, float* dst, int w);
/// Level 1 of undistortToHalf on map-row pixels [u, width): intensity (bilinear, as
/// undistortIntensityRow) and depth (the 3 % rule of downsampleDepthRow on the 2x2 raw
/// neighbourhood) from packed raw images of row stride `stride`; stops at a group with a pixel
/// outside the raw image; adds the number of valid depths written to *valid. `window_end`: as
/// for UndistortIntensityRowFn, for windows of 24 floats.
using UndistortHalfRowFn = int (*)(const float* raw_intensity, const float* raw_depth, ptrdiff_t stride,
                                   const int32_t* base, const float* ax, const float* ay, int u, int width,
                                   float* dst_intensity, float* dst_depth, size_t* valid, ptrdiff_t window_end);

/// Interior (value, d/du, d/dv, 0) texels of a row r with its upper and lower neighbours up,
/// dn, from column 1 on, 8 at a time, while a group ends before column w - 1; returns the
/// column where it stopped.
using GradientRowFn = int (*)(const float* r, const float* up, const float* dn, int w, float* dst);

/// Outputs [0, n) of downsampleIntensityRow, the 2x2 means (n <= w, a multiple of 8); returns n.
using DownsampleIntensityRowFn = int (*)(const float* r0, const float* r1, float* dst, int w);

/// Row loops compiled once per instruction set from pyramid_rows.inc (the same source, the
/// same bits): gray from packed 8-bit RGB; depth from uint16 (value * inv_scale, 0 and values
/// outside [min_depth, max_depth] missing = NaN).
using GrayFromRgbRowFn = void (*)(const uint8_t* src, int w, float* dst);
using DepthFromU16RowFn = void (*)(const uint8_t* src, ptrdiff_t pixel_stride, int w, float inv_scale, float min_depth,
                                   float max_depth, float* dst);

#define DENSEVO_PYRAMID_ROW_KERNELS                                                                        \
  void grayFromRgbRow(const uint8_t* src, int w, float* dst);                                             \
  void depthFromU16Row(const uint8_t* src, ptrdiff_t pixel_stride, int w, float inv_scale, float min_depth, \
                       float max_depth, float* dst);
namespace generic {
DENSEVO_PYRAMID_ROW_KERNELS
}  // namespace generic

namespace avx2 {
DENSEVO_PYRAMID_ROW_KERNELS
int undistortIntensityRow(const float* raw, ptrdiff_t stride, const int32_t* base, const float* ax, const float* ay,
                          int u, int width, float* dst, ptrdiff_t window_end);
int undistortDepthRow(const float* raw, ptrdiff_t stride, const int32_t* base, const float* ax, const float* ay,
                      int u, int width, float* dst, size_t* valid, ptrdiff_t window_end);
int downsampleDepthRow(const float* r0, const float* r1, float* dst, int w);
int downsampleIntensityRow(const float* r0, const float* r1, float* dst, int w);
int gradientRow(const float* r, const float* up, const float* dn, int w, float* dst);
int undistortHalfRow(const float* raw_intensity, const float* raw_depth, ptrdiff_t stride, const int32_t* base,
                     const float* ax, const float* ay, int u, int width, float* dst_intensity, float* dst_depth,
                     size_t* valid, ptrdiff_t window_end);
}  // namespace avx2
#undef DENSEVO_PYRAMID_ROW_KERNELS

}  // namespace kernels
}  // namespace densevo
