// The window sum of one centre of the HAC covariance (covariance_kernels.hpp), written once and
// compiled twice: by covariance.cpp for the build's baseline (kernels::generic) and by
// covariance_avx2.cpp with -mavx2 -mfma (kernels::avx2), with the 8-lane types of simd.hpp
// (same bits: multiplies and adds, no fusion). No include guard: the includer defines
// DENSEVO_ROWS_NAMESPACE first and has included covariance_kernels.hpp and simd.hpp.
#ifndef DENSEVO_ROWS_NAMESPACE
#error "define DENSEVO_ROWS_NAMESPACE before including covariance_rows.inc"
#endif

namespace densevo {
namespace kernels {
namespace DENSEVO_ROWS_NAMESPACE {

void addCentre(const float* slots, const int32_t* pixel_index, int w, int h, int radius, const float* kk, int u,
               int v, const float* gi, double* Md) {
  using namespace simd::DENSEVO_SIMD_ISA;
  const int span = 2 * radius + 1;
  F8 hs = set1(0.f);  // at most 289 terms of a few percent each: float suffices
  if (v >= radius && v + radius < h && u >= radius && u + radius < w) {
    // The whole window inside the image: no bounds checks, and a pixel without a score reads
    // the zero slot -1 instead of branching. The terms are summed in the same order as below.
    const int32_t* row = &pixel_index[static_cast<ptrdiff_t>(v - radius) * w + (u - radius)];
    const float* k = kk;
    for (int dv = 0; dv < span; ++dv, row += w)
      for (int du = 0; du < span; ++du)
        hs = add(hs, mul(set1(*k++), load8(slots + kScoreSlot * static_cast<ptrdiff_t>(row[du]))));
  } else {
    for (int dv = -radius; dv <= radius; ++dv) {
      const int vv = v + dv;
      if (vv < 0 || vv >= h) continue;
      const int32_t* row = &pixel_index[static_cast<ptrdiff_t>(vv) * w];
      for (int du = -radius; du <= radius; ++du) {
        const int uu = u + du;
        if (uu < 0 || uu >= w) continue;
        const int32_t q = row[uu];
        if (q < 0) continue;
        hs = add(hs, mul(set1(kk[(dv + radius) * span + du + radius]), load8(slots + kScoreSlot * static_cast<ptrdiff_t>(q))));
      }
    }
  }
  float hf[8];
  store8(hf, hs);
  double hd[8];
  for (int c = 0; c < 8; ++c) hd[c] = static_cast<double>(hf[c]);
  for (int a = 0; a < 6; ++a) {
    const double ga = static_cast<double>(gi[a]);
    for (int c = 0; c < 8; ++c) Md[8 * a + c] += ga * hd[c];
  }
}

}  // namespace DENSEVO_ROWS_NAMESPACE
}  // namespace kernels
}  // namespace densevo
