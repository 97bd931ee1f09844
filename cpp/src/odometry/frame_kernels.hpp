/// @file frame_kernels.hpp
/// Signature of the dispatched kernel of frame.cpp (raw pointers and C types only: included by
/// frame_avx2.cpp, see simd/simd.hpp).
#pragma once

#include <stddef.h>
#include <stdint.h>

namespace densevo {
namespace kernels {

/// Output arrays of pass 2 of selectReferencePoints (one entry per point).
struct PointArrays {
  float *x, *y, *z, *intensity;
  int32_t *u, *v;
};

/// Pass 2 of selectReferencePoints on row v from column u on, 8 pixels at a time: appends the
/// pixels with mask[u] set as points at out[*n..] (x = (u - cx) ifx z, y = yv z), left-packed,
/// while a whole group fits below `end` and before column w - 1; writes the 8 entries from *n
/// on (those past the selected ones are overwritten by the next store or lie below `end`).
/// Returns the column where it stopped and advances *n; bit-identical to the scalar loop.
using PackRowFn = int (*)(const float* ir, const float* zr, const uint8_t* mask, int u, int w, int v, float ifx,
                          float cx, float yv, const PointArrays* out, size_t* n, size_t end);

/// Pass 1 of selectReferencePoints on one row (frame_rows.inc, compiled once per instruction
/// set): mask[u] = 1 for the selected pixels u in [1, w-1), returns their number.
using MarkRowFn = int (*)(const float* ir, const float* iu, const float* id, const float* zr, const float* zu,
                          const float* zd, uint8_t* mask, int w, float g2min, int geometric_row);

/// Adaptive selection, first pass on one row (frame_rows.inc): g2[u] = |grad I|^2 (central
/// differences) for u in [1, w-1) with valid depth (zr[u] not NaN), -1 elsewhere.
using GradientRowFn = void (*)(const float* ir, const float* iu, const float* id, const float* zr, float* g2, int w);

/// Adaptive selection, marking pass on one row (frame_rows.inc): mask[u] = 1 for u in [1, w-1)
/// with valid depth and either g2[u] >= t2[u] and g2[u] > 0, or (geometric_row, u even and a
/// defined depth gradient); returns their number.
using MarkAdaptiveRowFn = int (*)(const float* g2, const float* t2, const float* zr, const float* zu,
                                  const float* zd, uint8_t* mask, int w, int geometric_row);

namespace generic {
int markRow(const float* ir, const float* iu, const float* id, const float* zr, const float* zu, const float* zd,
            uint8_t* mask, int w, float g2min, int geometric_row);
void gradientRow(const float* ir, const float* iu, const float* id, const float* zr, float* g2, int w);
int markAdaptiveRow(const float* g2, const float* t2, const float* zr, const float* zu, const float* zd,
                    uint8_t* mask, int w, int geometric_row);
}  // namespace generic

namespace avx2 {
int markRow(const float* ir, const float* iu, const float* id, const float* zr, const float* zu, const float* zd,
            uint8_t* mask, int w, float g2min, int geometric_row);
void gradientRow(const float* ir, const float* iu, const float* id, const float* zr, float* g2, int w);
int markAdaptiveRow(const float* g2, const float* t2, const float* zr, const float* zu, const float* zd,
                    uint8_t* mask, int w, int geometric_row);
int packRow(const float* ir, const float* zr, const uint8_t* mask, int u, int w, int v, float ifx, float cx,
            float yv, const PointArrays* out, size_t* n, size_t end);
}  // namespace avx2

}  // namespace kernels
}  // namespace densevo
