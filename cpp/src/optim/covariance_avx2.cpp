// AVX2 kernels of covariance.cpp (see covariance_kernels.hpp). Compiled with -mavx2 -mfma and
// called only on CPUs that have them (simd/dispatch.hpp); includes nothing but the SIMD header
// and C headers (see pyramid_avx2.cpp).
#include "covariance_kernels.hpp"

#include "densevo/simd/simd.hpp"

#if !DENSEVO_SIMD_HAVE_AVX2
#error "covariance_avx2.cpp must be compiled with -mavx2 -mfma"
#endif

#define DENSEVO_ROWS_NAMESPACE avx2
#include "covariance_rows.inc"
#undef DENSEVO_ROWS_NAMESPACE

namespace densevo {
namespace kernels {
namespace avx2 {

size_t scatterScores8(const float* __restrict wr, const float* const* J, const int32_t* __restrict point,
                      const int32_t* __restrict slot_of, const int32_t* __restrict pu, const int32_t* __restrict pv,
                      int w, float* __restrict field, int32_t* __restrict index, size_t b, size_t e) {
  using namespace simd::avx2;
  size_t i = b;
  for (; i + 8 <= e; i += 8) {
    const F8 wv = load8(wr + i);
    F8 rows[6], col[8];
    for (int a = 0; a < 6; ++a) rows[a] = mul(wv, load8(J[a] + i));
    transpose6x8(rows, col);
    for (int k = 0; k < 8; ++k) {
      const int32_t p = point[i + k];
      const size_t slot = slot_of ? static_cast<size_t>(slot_of[i + k]) : i + k;
      store8(field + kScoreSlot * slot, col[k]);
      index[static_cast<size_t>(pv[p]) * w + pu[p]] = static_cast<int32_t>(slot);
    }
  }
  return i;
}

}  // namespace avx2
}  // namespace kernels
}  // namespace densevo
