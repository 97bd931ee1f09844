// The blocked evaluation of the photometric and depth terms (residuals_kernels.hpp), written
// once and compiled twice: by residuals.cpp for the build's baseline (kernels::generic) and by
// residuals_avx2.cpp with -mavx2 -mfma (kernels::avx2), so that the AVX2 path is one call per
// range of points with the warp, the lookups and the Jacobians inlined together. No include
// guard: the includer defines DENSEVO_ROWS_NAMESPACE first and has included
// residuals_kernels.hpp, simd.hpp and <math.h>. C code only (no std::), see simd.hpp.
#ifndef DENSEVO_ROWS_NAMESPACE
#error "define DENSEVO_ROWS_NAMESPACE before including residuals_rows.inc"
#endif

namespace densevo {
namespace kernels {
namespace DENSEVO_ROWS_NAMESPACE {
namespace {

using namespace simd::DENSEVO_SIMD_ISA;

/// False for infinities and NaN (x - x is NaN for both).
inline bool finite(float x) { return x - x == 0.f; }

/// A hint to bring the cache line of p in (nothing where the compiler has no such builtin).
inline void prefetch(const float* p) {
#if defined(__GNUC__) || defined(__clang__)
  __builtin_prefetch(p);
#else
  (void)p;
#endif
}

/// Bilinear lookups at (U[i], V[i]) for i = idx[k] (i = k when idx is null), k < m, all inside
/// the image: channel 0 to S0[k], channels 1 and 2 times fx and fy to SU[k] and SV[k]. The two
/// texels of a row are one 8-float load, so a lookup is two loads, two multiplies, one
/// multiply-add and one add of the halves.
inline void sampleTexels(const float* texels, ptrdiff_t stride, const float* U, const float* V, const int* idx, int m,
                         float fx, float fy, float* S0, float* SU, float* SV) {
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

/// Phase C over q valid points: residual and Jacobian row from the warped point
/// p = (PX, PY, PZ), the reference point P = (X, Y, Z), the sampled value S0 and the gradient
/// (SU, SV) already scaled by the focal lengths. Photometric (kDepth false):
/// r = (gain I1 + offset) - I2(pi(p)), a = -grad I2 dpi/dp, and I1 to i1 unless null (exact
/// for gain 1 and offset 0, with or without fusion); depth: r = Z2(pi(p)) - p_z, a = grad Z2 dpi/dp - e_z;
/// J = [R^T a; P x R^T a]. Restrict pointers so that the loop vectorises (the arrays never
/// overlap).
template <bool kDepth>
inline void jacobianPhase(int q, const float* __restrict Rm, const float* __restrict X, const float* __restrict Y,
                          const float* __restrict Z, const float* __restrict PX, const float* __restrict PY,
                          const float* __restrict PZ, const float* __restrict I1, const float* __restrict S0,
                          const float* __restrict SU, const float* __restrict SV, float gain, float offset,
                          float* __restrict outr, float* __restrict j0, float* __restrict j1, float* __restrict j2,
                          float* __restrict j3, float* __restrict j4, float* __restrict j5, float* __restrict i1) {
  const float r00 = Rm[0], r01 = Rm[1], r02 = Rm[2], r10 = Rm[3], r11 = Rm[4], r12 = Rm[5];
  const float r20 = Rm[6], r21 = Rm[7], r22 = Rm[8];
  // Eight points at a time with the multiply-adds of simd.hpp (fused in the AVX2 set, the same
  // operations as the scalar loop below otherwise); negation as a product by -1, exact.
  const F8 R00 = set1(r00), R01 = set1(r01), R02 = set1(r02), R10 = set1(r10), R11 = set1(r11), R12 = set1(r12);
  const F8 R20 = set1(r20), R21 = set1(r21), R22 = set1(r22), one = set1(1.f), minus = set1(-1.f);
  const F8 G = set1(gain), O = set1(offset);
  int k = 0;
  for (; k + 8 <= q; k += 8) {
    const F8 iz = div(one, load8(PZ + k));
    const F8 gu = load8(SU + k), gv = load8(SV + k);
    const F8 g = fmadd(gu, load8(PX + k), mul(gv, load8(PY + k)));  // gu PX + gv PY
    F8 a0, a1, a2, r;
    if (kDepth) {
      a0 = mul(gu, iz);
      a1 = mul(gv, iz);
      a2 = sub(mul(mul(mul(minus, g), iz), iz), one);
      r = sub(load8(S0 + k), load8(PZ + k));
    } else {
      a0 = mul(mul(minus, gu), iz);
      a1 = mul(mul(minus, gv), iz);
      a2 = mul(mul(g, iz), iz);
      const F8 i = load8(I1 + k);
      r = sub(fmadd(G, i, O), load8(S0 + k));
      if (i1) store8(i1 + k, i);
    }
    const F8 b0 = fmadd(R20, a2, fmadd(R10, a1, mul(R00, a0)));
    const F8 b1 = fmadd(R21, a2, fmadd(R11, a1, mul(R01, a0)));
    const F8 b2 = fmadd(R22, a2, fmadd(R12, a1, mul(R02, a0)));
    const F8 x = load8(X + k), y = load8(Y + k), z = load8(Z + k);
    store8(outr + k, r);
    store8(j0 + k, b0);
    store8(j1 + k, b1);
    store8(j2 + k, b2);
    store8(j3 + k, fmadd(y, b2, mul(mul(minus, z), b1)));  // y b2 - z b1
    store8(j4 + k, fmadd(z, b0, mul(mul(minus, x), b2)));  // z b0 - x b2
    store8(j5 + k, fmadd(x, b1, mul(mul(minus, y), b0)));  // x b1 - y b0
  }
  for (; k < q; ++k) {
    const float iz = 1.f / PZ[k];
    const float gu = SU[k], gv = SV[k];
    float a0, a1, a2, r;
    if (kDepth) {
      a0 = gu * iz;
      a1 = gv * iz;
      a2 = -(gu * PX[k] + gv * PY[k]) * iz * iz - 1.f;
      r = S0[k] - PZ[k];
    } else {
      a0 = -gu * iz;
      a1 = -gv * iz;
      a2 = (gu * PX[k] + gv * PY[k]) * iz * iz;
      r = (gain * I1[k] + offset) - S0[k];
      if (i1) i1[k] = I1[k];
    }
    const float b0 = r00 * a0 + r10 * a1 + r20 * a2;
    const float b1 = r01 * a0 + r11 * a1 + r21 * a2;
    const float b2 = r02 * a0 + r12 * a1 + r22 * a2;
    const float x = X[k], y = Y[k], z = Z[k];
    outr[k] = r;
    j0[k] = b0;
    j1[k] = b1;
    j2[k] = b2;
    j3[k] = y * b2 - z * b1;
    j4[k] = z * b0 - x * b2;
    j5[k] = x * b1 - y * b0;
  }
}

/// Phase A of a block of n reference points (X, Y, Z): the warped points p = R P + t to
/// (PX, PY, PZ) and their pixels to (U, V) -- straight-line code that vectorises -- and the
/// indices of the points whose bilinear lookup stays inside the image (one pixel of margin:
/// the gradient images are zero on their border; NaN fails) to idx; returns their count.
inline int warpBlock(const ResidualInput& in, const float* X, const float* Y, const float* Z, int n, float* PX,
                     float* PY, float* PZ, float* U, float* V, int* valid, int* idx) {
  const float umax = static_cast<float>(in.width - 2), vmax = static_cast<float>(in.height - 2);
  const float* Rm = in.R;
  const float r00 = Rm[0], r01 = Rm[1], r02 = Rm[2], r10 = Rm[3], r11 = Rm[4], r12 = Rm[5];
  const float r20 = Rm[6], r21 = Rm[7], r22 = Rm[8];
  const float t0 = in.t[0], t1 = in.t[1], t2 = in.t[2];
  const float fx = in.fx, fy = in.fy, cx = in.cx, cy = in.cy, zmin = in.zmin;
  for (int l = 0; l < n; ++l) {
    const float px = r00 * X[l] + r01 * Y[l] + r02 * Z[l] + t0;
    const float py = r10 * X[l] + r11 * Y[l] + r12 * Z[l] + t1;
    const float pz = r20 * X[l] + r21 * Y[l] + r22 * Z[l] + t2;
    const float iz = 1.f / pz;
    const float u = fx * px * iz + cx;
    const float v = fy * py * iz + cy;
    PX[l] = px;
    PY[l] = py;
    PZ[l] = pz;
    U[l] = u;
    V[l] = v;
    valid[l] = (pz > zmin) & (u >= 1.f) & (v >= 1.f) & (u < umax) & (v < vmax);
  }
  int m = 0;
  for (int l = 0; l < n; ++l) {
    idx[m] = l;
    m += valid[l];
  }
  return m;
}

/// The evaluation in blocks of kBlock reference points:
///  A. warp every point and list those whose lookup stays inside the image (warpBlock);
///  B. the bilinear lookups of those points (gathers, scalar);
///  C. residual and Jacobian of the valid ones -- again straight-line code over contiguous
///     arrays -- written compactly to the output.
template <bool kDepth>
size_t evaluateBlocked(const ResidualInput& in, size_t begin, size_t end, float* out_r, float* const* out_j,
                       int32_t* out_point, float* out_i1) {
  constexpr int kBlock = 128;
  const float* texels = in.texels;
  const ptrdiff_t stride = in.stride;
  const float* Rm = in.R;
  const float fx = in.fx, fy = in.fy;
  const float gain = in.gain, offset = in.offset;
  size_t k_out = 0;

  alignas(64) float U[kBlock], V[kBlock], PX[kBlock], PY[kBlock], PZ[kBlock];
  alignas(64) int valid[kBlock];
  alignas(64) int idx[kBlock];
  alignas(64) float S0[kBlock], SU[kBlock], SV[kBlock];
  // Valid points gathered contiguously, so that phase C reads plain arrays and vectorises.
  alignas(64) float CX[kBlock], CY[kBlock], CZ[kBlock], CPX[kBlock], CPY[kBlock], CPZ[kBlock], CI[kBlock];

  for (size_t s = begin; s < end; s += kBlock) {
    const int n = end - s < static_cast<size_t>(kBlock) ? static_cast<int>(end - s) : kBlock;
    const float* X = in.x + s;
    const float* Y = in.y + s;
    const float* Z = in.z + s;
    const float* I1 = in.intensity + s;
    const int m = warpBlock(in, X, Y, Z, n, PX, PY, PZ, U, V, valid, idx);
    float* const r = out_r + k_out;
    float* const j[6] = {out_j[0] + k_out, out_j[1] + k_out, out_j[2] + k_out,
                         out_j[3] + k_out, out_j[4] + k_out, out_j[5] + k_out};
    int32_t* const pt = out_point + k_out;
    float* const i1 = !kDepth && out_i1 ? out_i1 + k_out : nullptr;
    if (!kDepth && m == n) {
      // Every point of the block projects inside (the common case): the photometric lookups
      // cannot fail, so phase C reads the block's own arrays and nothing is copied.
      sampleTexels(texels, stride, U, V, nullptr, n, fx, fy, S0, SU, SV);
      jacobianPhase<kDepth>(n, Rm, X, Y, Z, PX, PY, PZ, I1, S0, SU, SV, gain, offset, r, j[0], j[1], j[2], j[3], j[4],
                            j[5], i1);
      for (int k = 0; k < n; ++k) pt[k] = static_cast<int32_t>(s) + k;
      k_out += static_cast<size_t>(n);
      continue;
    }
    // B. lookups (gathers), then the valid ones (for the depth term: finite samples) moved to
    //    the front, with their reference and warped points.
    sampleTexels(texels, stride, U, V, idx, m, fx, fy, S0, SU, SV);
    int q = 0;
    for (int k = 0; k < m; ++k) {
      const int l = idx[k];
      if (kDepth && !(finite(S0[k]) && finite(SU[k]) && finite(SV[k]))) continue;
      idx[q] = l;
      S0[q] = S0[k];
      SU[q] = SU[k];
      SV[q] = SV[k];
      CX[q] = X[l];
      CY[q] = Y[l];
      CZ[q] = Z[l];
      CPX[q] = PX[l];
      CPY[q] = PY[l];
      CPZ[q] = PZ[l];
      if (!kDepth) CI[q] = I1[l];
      ++q;
    }
    // C. residuals and Jacobians (vectorised over the valid points).
    jacobianPhase<kDepth>(q, Rm, CX, CY, CZ, CPX, CPY, CPZ, CI, S0, SU, SV, gain, offset, r, j[0], j[1], j[2], j[3],
                          j[4], j[5], i1);
    for (int k = 0; k < q; ++k) pt[k] = static_cast<int32_t>(s) + idx[k];
    k_out += static_cast<size_t>(q);
  }
  return k_out;
}

/// The joint term's two rows (residuals_kernels.hpp), in blocks as evaluateBlocked: A. the warp
/// (shared by both rows); B. the lookups of the points inside the image in both images (the
/// intensity texels prefetched first, so that their cache misses overlap those of the depth
/// image); C. the photometric and the depth rows of those points, the depth row then replaced
/// by NaN and zeros where it is not defined (residuals_joint.hpp).
size_t evaluateJointBlocked(const ResidualInput& in, size_t begin, size_t end, float* out_r, float* const* out_j,
                            float* out_r2, float* const* out_j2, int32_t* out_point, float* out_i1) {
  constexpr int kBlock = 128;
  const float* Rm = in.R;
  const float fx = in.fx, fy = in.fy;
  const float slope = in.max_depth_slope;
  const size_t every = in.depth_every > 1 ? static_cast<size_t>(in.depth_every) : 1;
  const float nan = NAN;
  size_t k_out = 0;

  alignas(64) float U[kBlock], V[kBlock], PX[kBlock], PY[kBlock], PZ[kBlock];
  alignas(64) int valid[kBlock];
  alignas(64) int idx[kBlock];
  alignas(64) int didx[kBlock];  // the points of the block that may carry a depth row: their place k
  alignas(64) int dl[kBlock];    // ... and their index l in the block
  alignas(64) float S0[kBlock], SU[kBlock], SV[kBlock], SZ[kBlock], SZU[kBlock], SZV[kBlock];
  alignas(64) float CX[kBlock], CY[kBlock], CZ[kBlock], CPX[kBlock], CPY[kBlock], CPZ[kBlock], CI[kBlock];
  alignas(64) float DX[kBlock], DY[kBlock], DZ[kBlock], DPX[kBlock], DPY[kBlock], DPZ[kBlock];
  alignas(64) float DR[kBlock], DJ[6][kBlock];

  for (size_t s = begin; s < end; s += kBlock) {
    const int n = end - s < static_cast<size_t>(kBlock) ? static_cast<int>(end - s) : kBlock;
    const float* X = in.x + s;
    const float* Y = in.y + s;
    const float* Z = in.z + s;
    const float* I1 = in.intensity + s;
    const int m = warpBlock(in, X, Y, Z, n, PX, PY, PZ, U, V, valid, idx);
    for (int k = 0; k < m; ++k) {
      const int l = idx[k];
      const float* t0 = in.texels + 4 * (static_cast<ptrdiff_t>(static_cast<int>(V[l])) * in.stride +
                                         static_cast<int>(U[l]));
      prefetch(t0);
      prefetch(t0 + 4 * in.stride);
    }
    // The depth lookups: of every point inside, or of those on the stride only.
    int md = m;
    const int* looked_up = idx;
    if (every > 1) {
      md = 0;
      for (int k = 0; k < m; ++k) {
        const int l = idx[k];
        if ((s + static_cast<size_t>(l)) % every == 0) {
          didx[md] = k;
          dl[md] = l;
          ++md;
        }
      }
      looked_up = dl;
    }
    if (out_r2) sampleTexels(in.depth_texels, in.depth_stride, U, V, looked_up, md, fx, fy, SZ, SZU, SZV);
    sampleTexels(in.texels, in.stride, U, V, idx, m, fx, fy, S0, SU, SV);
    for (int k = 0; k < m; ++k) {
      const int l = idx[k];
      CX[k] = X[l];
      CY[k] = Y[l];
      CZ[k] = Z[l];
      CPX[k] = PX[l];
      CPY[k] = PY[l];
      CPZ[k] = PZ[l];
      CI[k] = I1[l];
    }
    jacobianPhase<false>(m, Rm, CX, CY, CZ, CPX, CPY, CPZ, CI, S0, SU, SV, in.gain, in.offset, out_r + k_out,
                         out_j[0] + k_out, out_j[1] + k_out, out_j[2] + k_out, out_j[3] + k_out, out_j[4] + k_out,
                         out_j[5] + k_out, out_i1 ? out_i1 + k_out : nullptr);
    if (out_r2 && every == 1) {
      // Every point may carry a depth row: the rows of all of them, then NaN and a zero
      // Jacobian where it is not defined (a sample, or the slope |SZU| or |SZV| (= f |dZ/du|)
      // above the limit).
      jacobianPhase<true>(m, Rm, CX, CY, CZ, CPX, CPY, CPZ, CI, SZ, SZU, SZV, in.gain, in.offset, out_r2 + k_out,
                          out_j2[0] + k_out, out_j2[1] + k_out, out_j2[2] + k_out, out_j2[3] + k_out,
                          out_j2[4] + k_out, out_j2[5] + k_out, nullptr);
      for (int k = 0; k < m; ++k) {
        bool has = finite(SZ[k]) && finite(SZU[k]) && finite(SZV[k]);
        if (slope > 0.f) {
          const float lim = slope * CPZ[k];
          has = has && SZU[k] <= lim && SZU[k] >= -lim && SZV[k] <= lim && SZV[k] >= -lim;
        }
        if (has) continue;
        out_r2[k_out + k] = nan;
        for (int d = 0; d < 6; ++d) out_j2[d][k_out + k] = 0.f;
      }
    } else if (out_r2) {
      // The points on the stride only: their rows computed compactly and put in place; the
      // others hold NaN and a zero Jacobian.
      for (int k = 0; k < m; ++k) {
        out_r2[k_out + k] = nan;
        for (int d = 0; d < 6; ++d) out_j2[d][k_out + k] = 0.f;
      }
      int q = 0;
      for (int j = 0; j < md; ++j) {
        const int l = dl[j];
        if (!(finite(SZ[j]) && finite(SZU[j]) && finite(SZV[j]))) continue;
        if (slope > 0.f) {
          const float lim = slope * PZ[l];
          if (!(SZU[j] <= lim && SZU[j] >= -lim && SZV[j] <= lim && SZV[j] >= -lim)) continue;
        }
        didx[q] = didx[j];
        SZ[q] = SZ[j];
        SZU[q] = SZU[j];
        SZV[q] = SZV[j];
        DX[q] = X[l];
        DY[q] = Y[l];
        DZ[q] = Z[l];
        DPX[q] = PX[l];
        DPY[q] = PY[l];
        DPZ[q] = PZ[l];
        ++q;
      }
      jacobianPhase<true>(q, Rm, DX, DY, DZ, DPX, DPY, DPZ, nullptr, SZ, SZU, SZV, in.gain, in.offset, DR, DJ[0], DJ[1],
                          DJ[2], DJ[3], DJ[4], DJ[5], nullptr);
      for (int j = 0; j < q; ++j) {
        const size_t o = k_out + static_cast<size_t>(didx[j]);
        out_r2[o] = DR[j];
        for (int d = 0; d < 6; ++d) out_j2[d][o] = DJ[d][j];
      }
    }
    int32_t* const pt = out_point + k_out;
    for (int k = 0; k < m; ++k) pt[k] = static_cast<int32_t>(s) + idx[k];
    k_out += static_cast<size_t>(m);
  }
  return k_out;
}

}  // namespace

size_t evaluatePhotometric(const ResidualInput& in, size_t begin, size_t end, float* r, float* const* j, int32_t* point,
                           float* i1) {
  return evaluateBlocked<false>(in, begin, end, r, j, point, i1);
}

size_t evaluateDepth(const ResidualInput& in, size_t begin, size_t end, float* r, float* const* j, int32_t* point,
                     float* i1) {
  return evaluateBlocked<true>(in, begin, end, r, j, point, i1);
}

size_t evaluateJoint(const ResidualInput& in, size_t begin, size_t end, float* r, float* const* j, float* r2,
                     float* const* j2, int32_t* point, float* i1) {
  return evaluateJointBlocked(in, begin, end, r, j, r2, j2, point, i1);
}

}  // namespace DENSEVO_ROWS_NAMESPACE
}  // namespace kernels
}  // namespace densevo
