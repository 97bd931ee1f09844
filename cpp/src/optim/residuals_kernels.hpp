/// @file residuals_kernels.hpp
/// Signatures of the dispatched kernels of residuals.cpp (raw pointers and C types only:
/// included by residuals_avx2.cpp, see simd/simd.hpp).
#pragma once

#include <stddef.h>
#include <stdint.h>

namespace densevo {
namespace kernels {

/// What the evaluation of one term reads, as plain values: the reference points (x, y, z and
/// the reference intensity, indexed by point), the current image of Texel4 (4 floats per
/// texel, `stride` texels per row, width x height; texels may be null when the image is
/// empty), the rotation R (row-major) and translation t of T_cur_ref, the intrinsics and the
/// minimum depth of a warped point.
struct ResidualInput {
  const float* x;
  const float* y;
  const float* z;
  const float* intensity;
  const float* texels;
  ptrdiff_t stride;
  int width;
  int height;
  float R[9];
  float t[3];
  float fx, fy, cx, cy, zmin;
  float gain, offset;  ///< photometric: r = (gain I1 + offset) - I2 (1 and 0: the plain residual)
  /// The joint term only: the current depth image of Texel4 (same size as `texels`) and its
  /// stride (null for the single terms), the depth row on the points whose index is a multiple
  /// of depth_every, and the largest slope of the depth row (0: no limit).
  const float* depth_texels = nullptr;
  ptrdiff_t depth_stride = 0;
  int depth_every = 1;
  float max_depth_slope = 0.f;
};

/// Residuals and Jacobian rows of the reference points [begin, end) (residuals.cpp, evaluated
/// in blocks of 128 points: warp, bilinear lookups of the points inside the image, residual and
/// Jacobian of the valid ones), written compactly to r[k], j[0..5][k] and point[k] (the index
/// of the reference point) for k < the returned count, and, when i1 is not null, the
/// reference intensity of the point to i1[k] (photometric only). The lookup of the four channels at
/// (x, y), with T00, T01 the texels of the upper row, T10, T11 of the lower one and (ax, ay)
/// the fractional position: top = ((1 - ax) T00, ax T01), mix = top + ay (bottom - top),
/// value = mix.lo + mix.hi, with one rounding for ay (bottom - top) + top where FMA is used
/// (AVX2), two otherwise; the residuals and Jacobians of groups of eight valid points use
/// multiply-adds likewise (fused with AVX2). The warp and the choice of the valid points are
/// the same operations in both kernel sets (the same points in the same order).
/// Written once in residuals_rows.inc.
using EvaluateResidualsFn = size_t (*)(const ResidualInput& in, size_t begin, size_t end, float* r, float* const* j,
                                       int32_t* point, float* i1);

/// Both rows of the joint photometric + depth term (residuals_joint.hpp) of the reference
/// points [begin, end) whose warped pixel lies inside the image: the photometric row (of
/// `texels`, with gain and offset) to r and j[0..5], the depth row (of `depth_texels`) to r2 and
/// j2[0..5] unless r2 is null, the point index to point, and the reference intensity to i1
/// unless it is null (for the brightness model, as EvaluateResidualsFn). Where the depth row is not defined
/// (a sample or its gradient not finite, the slope |SZU| or |SZV| above max_depth_slope * p_z,
/// or the point's index not a multiple of depth_every) r2 is NaN and j2 is 0. The warp, the
/// lookups and the rows are the operations of EvaluateResidualsFn: each row is the single
/// term's at the same point, up to the rounding of a multiply-add where a point falls in a group
/// of eight in one and in the tail in the other.
using EvaluateJointFn = size_t (*)(const ResidualInput& in, size_t begin, size_t end, float* r, float* const* j,
                                   float* r2, float* const* j2, int32_t* point, float* i1);

namespace generic {
size_t evaluatePhotometric(const ResidualInput& in, size_t begin, size_t end, float* r, float* const* j, int32_t* point,
                           float* i1);
size_t evaluateDepth(const ResidualInput& in, size_t begin, size_t end, float* r, float* const* j, int32_t* point,
                     float* i1);
size_t evaluateJoint(const ResidualInput& in, size_t begin, size_t end, float* r, float* const* j, float* r2,
                     float* const* j2, int32_t* point, float* i1);
}  // namespace generic
namespace avx2 {
size_t evaluatePhotometric(const ResidualInput& in, size_t begin, size_t end, float* r, float* const* j, int32_t* point,
                           float* i1);
size_t evaluateDepth(const ResidualInput& in, size_t begin, size_t end, float* r, float* const* j, int32_t* point,
                     float* i1);
size_t evaluateJoint(const ResidualInput& in, size_t begin, size_t end, float* r, float* const* j, float* r2,
                     float* const* j2, int32_t* point, float* i1);
}  // namespace avx2

}  // namespace kernels
}  // namespace densevo
