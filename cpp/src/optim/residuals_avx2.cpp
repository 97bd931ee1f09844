// AVX2 kernels of residuals.cpp (see residuals_kernels.hpp). Compiled with -mavx2 -mfma and
// called only on CPUs that have them (simd/dispatch.hpp); includes nothing but the SIMD header
// and C headers (see pyramid_avx2.cpp).
#include "residuals_kernels.hpp"

#include "densevo/simd/simd.hpp"

#include <math.h>

#if !DENSEVO_SIMD_HAVE_AVX2
#error "residuals_avx2.cpp must be compiled with -mavx2 -mfma"
#endif

#define DENSEVO_ROWS_NAMESPACE avx2
#include "residuals_rows.inc"
#undef DENSEVO_ROWS_NAMESPACE
