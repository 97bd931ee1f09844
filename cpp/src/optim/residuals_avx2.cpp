// AVX2 kernel of residuals.cpp (see residuals_kernels.hpp). Compiled with -mavx2 -mfma and
// called only on CPUs that have them (simd/dispatch.hpp); includes nothing but the SIMD header
// and C headers (see pyramid_avx2.cpp).
#include "residuals_kernels.hpp"

#include "densevo/simd/simd.hpp"

#if !DENSEVO_SIMD_HAVE_AVX2
#error "residuals_avx2.cpp must be compiled with -mavx2 -mfma"
#endif

namespace densevo {
namespace kernels {
namespace avx2 {

void sampleTexels(const float* texels, ptrdiff_t stride, const float* U, const float* V, const int* idx, int m,
                  float fx, float fy, float* S0, float* SU, float* SV) {
  using namespace simd::avx2;
  // The two texels of a row are one 8-float load, so a lookup is two loads, two multiplies,
  // one multiply-add and one add of the halves.
  for (int k = 0; k < m; ++k) {
    const int i = idx ? idx[k] : k;
    const float x = U[i], y = V[i];
    const int x0 = static_cast<int>(x);
    const int y0 = static_cast<int>(y);
    const float ax = x - static_cast<float>(x0);
    const float ay = y - static_cast<float>(y0);
    const float* r0 = texels + 4 * (static_cast<ptrdiff_t>(y0) * stride + x0);
    const float* r1 = r0 + 4 * stride;
    const F8 wx = halves(1.f - ax, ax);
    const F8 top = mul(load8(r0), wx);  // (1-ax) T00 | ax T01
    const F8 bot = mul(load8(r1), wx);  // (1-ax) T10 | ax T11
    float out[4];
    store4(out, addHalves(fmadd(sub(bot, top), set1(ay), top)));
    S0[k] = out[0];
    SU[k] = out[1] * fx;
    SV[k] = out[2] * fy;
  }
}

}  // namespace avx2
}  // namespace kernels
}  // namespace densevo
