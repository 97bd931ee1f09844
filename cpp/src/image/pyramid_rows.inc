// The per-row loops of the frame passes as plain C++ on raw pointers, written once and compiled
// twice: by pyramid.cpp for the build's baseline (namespace kernels::generic) and by
// pyramid_avx2.cpp with -mavx2 -mfma (namespace kernels::avx2), where the compiler vectorises
// them with 8-float vectors. -ffp-contract=off and no reassociation (no -ffast-math), so both
// compilations give the same bits. No include guard: the includer defines
// DENSEVO_ROWS_NAMESPACE first and has included pyramid_kernels.hpp; C headers only.
#ifndef DENSEVO_ROWS_NAMESPACE
#error "define DENSEVO_ROWS_NAMESPACE before including pyramid_rows.inc"
#endif

namespace densevo {
namespace kernels {
namespace DENSEVO_ROWS_NAMESPACE {

void grayFromRgbRow(const uint8_t* __restrict src, int w, float* __restrict dst) {
  // BT.601 luma of 8-bit RGB, scaled to [0, 1].
  const float kR = 0.299f / 255.f, kG = 0.587f / 255.f, kB = 0.114f / 255.f;
  for (int x = 0; x < w; ++x) dst[x] = kR * src[3 * x] + kG * src[3 * x + 1] + kB * src[3 * x + 2];
}

void depthFromU16Row(const uint8_t* __restrict src, ptrdiff_t pixel_stride, int w, float inv_scale, float min_depth,
                     float max_depth, float* __restrict dst) {
  const uint32_t nan_bits = 0x7FC00000u;  // the quiet NaN (missing depth)
  float nan;
  memcpy(&nan, &nan_bits, sizeof(nan));
  auto convert = [&](uint16_t raw) {
    const float z = static_cast<float>(raw) * inv_scale;
    // Branch-free (bitwise &, one select), so that the loop vectorises; 0 is missing.
    const int ok = (raw != 0) & (z >= min_depth) & (z <= max_depth);
    return ok ? z : nan;
  };
  if (pixel_stride == 2) {  // packed: a loop with a constant stride, which vectorises
    for (int x = 0; x < w; ++x) {
      uint16_t raw;
      memcpy(&raw, src + 2 * x, sizeof(raw));
      dst[x] = convert(raw);
    }
    return;
  }
  for (int x = 0; x < w; ++x) {
    uint16_t raw;
    memcpy(&raw, src + x * pixel_stride, sizeof(raw));
    dst[x] = convert(raw);
  }
}

}  // namespace DENSEVO_ROWS_NAMESPACE
}  // namespace kernels
}  // namespace densevo
