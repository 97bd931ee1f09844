/// @file covariance_kernels.hpp
/// Signatures of the dispatched kernels of covariance.cpp (raw pointers and C types only:
/// included by covariance_avx2.cpp, see simd/simd.hpp).
#pragma once

#include <stddef.h>
#include <stdint.h>

namespace densevo {
namespace kernels {

/// Floats per score slot: 6 entries and 2 of padding, so that a window sum adds one 8-wide
/// vector per neighbour.
constexpr int kScoreSlot = 8;

/// Scores of [b, e) into 8-float slots: slot s = (slot_of ? slot_of[i] : i) of residual i gets
/// (wr[i] J_0[i], ..., wr[i] J_5[i], 0, 0), and index[v_p w + u_p] = s for its point p =
/// point[i]. Returns the first i not done (the caller's scalar loop does the rest, and is the
/// generic path): eight residuals at a time are multiplied as six 8-wide rows and transposed
/// into eight slots. The products are the same single multiplications as one at a time, so the
/// slots are bit-identical either way.
using ScatterScoresFn = size_t (*)(const float* wr, const float* const* J, const int32_t* point,
                                   const int32_t* slot_of, const int32_t* pu, const int32_t* pv, int w, float* field,
                                   int32_t* index, size_t b, size_t e);

/// Window of one centre: adds g_i h_i^T to Md (6 rows of 8 double lanes, row-major; lanes 6
/// and 7 get zeros), where g_i = gi and h_i = sum_j k_ij g_j over the window of radius R
/// around pixel (u, v) of a w x h image. `slots` holds the 8-float slots (slot -1, just before
/// it, is all zeros), `pixel_index` maps pixels to slots (-1: none), `kk` is the (2R+1)^2 table
/// of window weights, row by row. h_i is summed in float lanes in window order with multiplies
/// and adds (no fusion), so both kernel sets give the same bits. Written once in
/// covariance_rows.inc.
using AddCentreFn = void (*)(const float* slots, const int32_t* pixel_index, int w, int h, int radius,
                             const float* kk, int u, int v, const float* gi, double* Md);

namespace generic {
void addCentre(const float* slots, const int32_t* pixel_index, int w, int h, int radius, const float* kk, int u,
               int v, const float* gi, double* Md);
}  // namespace generic
namespace avx2 {
size_t scatterScores8(const float* wr, const float* const* J, const int32_t* point, const int32_t* slot_of,
                      const int32_t* pu, const int32_t* pv, int w, float* field, int32_t* index, size_t b, size_t e);
void addCentre(const float* slots, const int32_t* pixel_index, int w, int h, int radius, const float* kk, int u,
               int v, const float* gi, double* Md);
}  // namespace avx2

}  // namespace kernels
}  // namespace densevo
