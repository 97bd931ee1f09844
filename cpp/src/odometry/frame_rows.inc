// The per-row passes of selectReferencePoints, written once and compiled twice: by frame.cpp
// for the build's baseline (kernels::generic) and by frame_avx2.cpp with -mavx2 -mfma
// (kernels::avx2), where the compiler vectorises it with 8-float vectors (same bits: no
// contraction, no reassociation). No include guard: the includer defines
// DENSEVO_ROWS_NAMESPACE first and has included frame_kernels.hpp; C headers only.
#ifndef DENSEVO_ROWS_NAMESPACE
#error "define DENSEVO_ROWS_NAMESPACE before including frame_rows.inc"
#endif

namespace densevo {
namespace kernels {
namespace DENSEVO_ROWS_NAMESPACE {

int markRow(const float* __restrict ir, const float* __restrict iu, const float* __restrict id,
            const float* __restrict zr, const float* __restrict zu, const float* __restrict zd,
            uint8_t* __restrict mask, int w, float g2min, int geometric_row) {
  const int geo = geometric_row ? 1 : 0;
  int n = 0;
  for (int u = 1; u < w - 1; ++u) {
    const float gx = 0.5f * (ir[u + 1] - ir[u - 1]);
    const float gy = 0.5f * (id[u] - iu[u]);
    const int textured = gx * gx + gy * gy >= g2min;
    // Pixels without intensity gradient carry only geometric information, which varies
    // slowly over smooth surfaces: keep every other one in each direction.
    const float zx = zr[u + 1] - zr[u - 1], zy = zd[u] - zu[u];
    // d - d == 0 exactly when d is finite (inf - inf and NaN - NaN are NaN).
    const int geometric = geo & ((u & 1) ^ 1) & (zx - zx == 0.f) & (zy - zy == 0.f);
    const int selected = (zr[u] == zr[u]) & (textured | geometric);  // z == z: valid depth
    mask[u] = static_cast<uint8_t>(selected);
    n += selected;
  }
  return n;
}

void gradientRow(const float* __restrict ir, const float* __restrict iu, const float* __restrict id,
                 const float* __restrict zr, float* __restrict g2, int w) {
  for (int u = 1; u < w - 1; ++u) {
    const float gx = 0.5f * (ir[u + 1] - ir[u - 1]);
    const float gy = 0.5f * (id[u] - iu[u]);
    const int valid = zr[u] == zr[u];  // z == z: valid depth
    // g when valid, else -1, without a branch (a select is not vectorised): g is finite.
    g2[u] = (gx * gx + gy * gy) * static_cast<float>(valid) + static_cast<float>(valid - 1);
  }
}

int markAdaptiveRow(const float* __restrict g2, const float* __restrict t2, const float* __restrict zr,
                    const float* __restrict zu, const float* __restrict zd, uint8_t* __restrict mask, int w,
                    int geometric_row) {
  const int geo = geometric_row ? 1 : 0;
  int n = 0;
  for (int u = 1; u < w - 1; ++u) {
    const int textured = (g2[u] >= t2[u]) & (g2[u] > 0.f);
    const float zx = zr[u + 1] - zr[u - 1], zy = zd[u] - zu[u];
    const int geometric = geo & ((u & 1) ^ 1) & (zx - zx == 0.f) & (zy - zy == 0.f);
    const int selected = (zr[u] == zr[u]) & (textured | geometric);
    mask[u] = static_cast<uint8_t>(selected);
    n += selected;
  }
  return n;
}

}  // namespace DENSEVO_ROWS_NAMESPACE
}  // namespace kernels
}  // namespace densevo
