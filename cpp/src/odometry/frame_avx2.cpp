// AVX2 kernel of frame.cpp (see frame_kernels.hpp). Compiled with -mavx2 -mfma and called only
// on CPUs that have them (simd/dispatch.hpp); includes nothing but the SIMD header and C
// headers (see pyramid_avx2.cpp).
#include "frame_kernels.hpp"

#include "densevo/simd/simd.hpp"

#if !DENSEVO_SIMD_HAVE_AVX2
#error "frame_avx2.cpp must be compiled with -mavx2 -mfma"
#endif

#include <string.h>

#define DENSEVO_ROWS_NAMESPACE avx2
#include "frame_rows.inc"
#undef DENSEVO_ROWS_NAMESPACE

namespace densevo {
namespace kernels {
namespace avx2 {

namespace {
using namespace simd::avx2;

/// For each 8-bit mask, the lane numbers of its set bits in increasing order, one per byte
/// (the unused bytes 0): the permutation that left-packs those lanes.
struct PackTable {
  uint64_t lanes[256];
};
constexpr PackTable makePackTable() {
  PackTable t{};
  for (int m = 0; m < 256; ++m) {
    uint64_t packed = 0;
    int k = 0;
    for (int lane = 0; lane < 8; ++lane)
      if (m & (1 << lane)) packed |= static_cast<uint64_t>(lane) << (8 * k++);
    t.lanes[m] = packed;
  }
  return t;
}
constexpr PackTable kPackTable = makePackTable();
}  // namespace

int packRow(const float* ir, const float* zr, const uint8_t* mask, int u, int w, int v, float ifx, float cx,
            float yv, const PointArrays* out, size_t* n_io, size_t end) {
  // The lane numbers of the selected pixels (a table lookup on the mask bits) permute every
  // output vector, which is stored whole at n. Same arithmetic as the scalar loop of frame.cpp,
  // without its mispredicted branch per pixel.
  const F8 vcx = set1(cx), vifx = set1(ifx), vyv = set1(yv);
  const I8 vv = set1i(v);
  size_t n = *n_io;
  for (; u + 8 <= w - 1 && n + 8 <= end; u += 8) {
    uint64_t bytes;
    memcpy(&bytes, mask + u, 8);
    const unsigned bits = nonZeroBytes(bytes);
    if (bits == 0) continue;
    const I8 perm = widenBytes(kPackTable.lanes[bits]);
    const I8 uu = iota8(u);
    const F8 z = load8(zr + u);
    const F8 x = mul(mul(sub(toFloat(uu), vcx), vifx), z);
    const F8 y = mul(vyv, z);
    store8(out->x + n, permute(x, perm));
    store8(out->y + n, permute(y, perm));
    store8(out->z + n, permute(z, perm));
    store8(out->intensity + n, permute(load8(ir + u), perm));
    store8i(out->u + n, permute(uu, perm));
    store8i(out->v + n, vv);
    n += static_cast<size_t>(popcount32(bits));
  }
  *n_io = n;
  return u;
}

}  // namespace avx2
}  // namespace kernels
}  // namespace densevo
