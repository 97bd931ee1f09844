// The pass of the Student-t scale iteration (scale_kernels.hpp), written once and compiled
// twice: by robust.cpp for the build's baseline (kernels::generic) and by scale_avx2.cpp with
// -mavx2 -mfma (kernels::avx2). No include guard: the includer defines DENSEVO_ROWS_NAMESPACE
// first and has included scale_kernels.hpp. C code only (no std::), see simd/simd.hpp.
#ifndef DENSEVO_ROWS_NAMESPACE
#error "define DENSEVO_ROWS_NAMESPACE before including scale_rows.inc"
#endif

namespace densevo {
namespace kernels {
namespace DENSEVO_ROWS_NAMESPACE {

double studentTPass(const float* r, size_t n, float inv_sigma, float nu) {
  // Bound on (r / sigma)^2: beyond it the residual's term u^2/(nu+u^2) is 1 in float anyway,
  // and the bound turns an overflowing square (inf) into a finite value so that inf / inf
  // cannot produce NaN.
  const float kMaxU2 = 1e30f;
  const size_t kLanes = 8;
  double acc[kLanes] = {};
  size_t i = 0;
  for (; i + kLanes <= n; i += kLanes) {
    for (size_t j = 0; j < kLanes; ++j) {
      const float u = r[i + j] * inv_sigma;
      const float uu = u * u;
      const float u2 = kMaxU2 < uu ? kMaxU2 : uu;  // std::min(uu, kMaxU2)
      acc[j] += static_cast<double>(u2 / (nu + u2));
    }
  }
  double tail = 0.0;
  for (; i < n; ++i) {
    const float u = r[i] * inv_sigma;
    const float uu = u * u;
    const float u2 = kMaxU2 < uu ? kMaxU2 : uu;
    tail += static_cast<double>(u2 / (nu + u2));
  }
  return ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7])) + tail;
}

}  // namespace DENSEVO_ROWS_NAMESPACE
}  // namespace kernels
}  // namespace densevo
