#include "densevo/optim/residuals.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>

#include "densevo/simd/dispatch.hpp"
#include "residuals_kernels.hpp"

namespace densevo {

namespace {

/// The generic lookups of residuals_kernels.hpp: the AVX2 kernel's operations lane by lane,
/// without the fused multiply-add.
void sampleTexelsGeneric(const float* texels, std::ptrdiff_t stride, const float* U, const float* V, const int* idx,
                         int m, float fx, float fy, float* S0, float* SU, float* SV) {
  for (int k = 0; k < m; ++k) {
    const int i = idx ? idx[k] : k;
    const float x = U[i], y = V[i];
    const int x0 = static_cast<int>(x);
    const int y0 = static_cast<int>(y);
    const float ax = x - static_cast<float>(x0);
    const float ay = y - static_cast<float>(y0);
    const float* r0 = texels + 4 * (static_cast<std::ptrdiff_t>(y0) * stride + x0);
    const float* r1 = r0 + 4 * stride;
    const float wx[8] = {1.f - ax, 1.f - ax, 1.f - ax, 1.f - ax, ax, ax, ax, ax};
    float mix[8];
    for (int c = 0; c < 8; ++c) {
      const float top = r0[c] * wx[c], bot = r1[c] * wx[c];
      mix[c] = (bot - top) * ay + top;
    }
    S0[k] = mix[0] + mix[4];
    SU[k] = (mix[1] + mix[5]) * fx;
    SV[k] = (mix[2] + mix[6]) * fy;
  }
}

const simd::Kernel<kernels::SampleTexelsFn> kSampleTexels{&sampleTexelsGeneric,
                                                          DENSEVO_AVX2_KERNEL(kernels::avx2::sampleTexels)};

/// The shared evaluation of both terms, in blocks of kBlock reference points:
///  A. warp every point, p = R P + t, and its pixel (u, v) -- straight-line code over the
///     block that vectorises -- and list the points whose lookup stays inside the image;
///  B. the bilinear lookups of those points (gathers, scalar);
///  C. residual and Jacobian of the valid ones -- again straight-line code over contiguous
///     arrays -- written compactly to the output.
/// Term::kDepth selects the residual: photometric r = I1 - I2(pi(p)) with a = -grad I2 dpi/dp,
/// or geometric r = Z2(pi(p)) - p_z with a = grad Z2 dpi/dp - e_z; J = [R^T a; P x R^T a].
/// Phase C of evaluateBlocked over q valid points: residual and Jacobian row from the warped
/// point p = (PX, PY, PZ), the reference point P = (X, Y, Z), the sampled value S0 and the
/// gradient (SU, SV) already scaled by the focal lengths. A function of its own with restrict
/// pointers so that the loop vectorises (the arrays never overlap).
template <bool kDepth>
void jacobianPhase(int q, const float* __restrict Rm, const float* __restrict X, const float* __restrict Y,
                   const float* __restrict Z, const float* __restrict PX, const float* __restrict PY,
                   const float* __restrict PZ, const float* __restrict I1, const float* __restrict S0,
                   const float* __restrict SU, const float* __restrict SV, float* __restrict outr,
                   float* __restrict j0, float* __restrict j1, float* __restrict j2, float* __restrict j3,
                   float* __restrict j4, float* __restrict j5) {
  const float r00 = Rm[0], r01 = Rm[1], r02 = Rm[2], r10 = Rm[3], r11 = Rm[4], r12 = Rm[5];
  const float r20 = Rm[6], r21 = Rm[7], r22 = Rm[8];
  for (int k = 0; k < q; ++k) {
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
      r = I1[k] - S0[k];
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

template <bool kDepth>
std::size_t evaluateBlocked(const LevelContext& c, const Eigen::Matrix3f& R, const Eigen::Vector3f& t,
                            std::size_t begin, std::size_t end, ResidualBuffer& out, std::size_t out_begin) {
  constexpr int kBlock = 128;
  const ReferencePoints& ref = *c.ref;
  const ImageView<const Texel4> img = (kDepth ? c.cur_depth : c.cur_intensity)->view();
  const float* texels = img.data ? img.data->c : nullptr;
  const kernels::SampleTexelsFn sample = kSampleTexels.get();
  const float umax = static_cast<float>(img.width - 2), vmax = static_cast<float>(img.height - 2);
  const float r00 = R(0, 0), r01 = R(0, 1), r02 = R(0, 2), r10 = R(1, 0), r11 = R(1, 1), r12 = R(1, 2);
  const float r20 = R(2, 0), r21 = R(2, 1), r22 = R(2, 2);
  const float t0 = t(0), t1 = t(1), t2 = t(2);
  const float Rm[9] = {r00, r01, r02, r10, r11, r12, r20, r21, r22};
  const float fx = c.fx, fy = c.fy, cx = c.cx, cy = c.cy, zmin = c.min_depth;
  std::size_t k_out = out_begin;

  alignas(64) float U[kBlock], V[kBlock], PX[kBlock], PY[kBlock], PZ[kBlock];
  alignas(64) int valid[kBlock];
  alignas(64) int idx[kBlock];
  alignas(64) float S0[kBlock], SU[kBlock], SV[kBlock];
  // Valid points gathered contiguously, so that phase C reads plain arrays and vectorises.
  alignas(64) float CX[kBlock], CY[kBlock], CZ[kBlock], CPX[kBlock], CPY[kBlock], CPZ[kBlock], CI[kBlock];

  for (std::size_t s = begin; s < end; s += kBlock) {
    const int n = static_cast<int>(std::min<std::size_t>(kBlock, end - s));
    const float* X = ref.x.data() + s;
    const float* Y = ref.y.data() + s;
    const float* Z = ref.z.data() + s;
    const float* I1 = ref.intensity.data() + s;
    // A. warp (vectorised).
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
      // One pixel of margin: the gradient images are zero on their border. NaN fails.
      valid[l] = (pz > zmin) & (u >= 1.f) & (v >= 1.f) & (u < umax) & (v < vmax);
    }
    int m = 0;
    for (int l = 0; l < n; ++l) {
      idx[m] = l;
      m += valid[l];
    }
    if (!kDepth && m == n) {
      // Every point of the block projects inside (the common case): the photometric lookups
      // cannot fail, so phase C reads the block's own arrays and nothing is copied.
      sample(texels, img.stride, U, V, nullptr, n, fx, fy, S0, SU, SV);
      jacobianPhase<kDepth>(n, Rm, X, Y, Z, PX, PY, PZ, I1, S0, SU, SV, out.r.data() + k_out,
                            out.j[0].data() + k_out, out.j[1].data() + k_out, out.j[2].data() + k_out,
                            out.j[3].data() + k_out, out.j[4].data() + k_out, out.j[5].data() + k_out);
      std::int32_t* pt = out.point.data() + k_out;
      for (int k = 0; k < n; ++k) pt[k] = static_cast<std::int32_t>(s) + k;
      k_out += n;
      continue;
    }
    // B. lookups (gathers), then the valid ones (for the depth term: finite samples) moved to
    //    the front, with their reference and warped points.
    sample(texels, img.stride, U, V, idx, m, fx, fy, S0, SU, SV);
    int q = 0;
    for (int k = 0; k < m; ++k) {
      const int l = idx[k];
      if (kDepth && !(std::isfinite(S0[k]) && std::isfinite(SU[k]) && std::isfinite(SV[k]))) continue;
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
    jacobianPhase<kDepth>(q, Rm, CX, CY, CZ, CPX, CPY, CPZ, CI, S0, SU, SV, out.r.data() + k_out,
                          out.j[0].data() + k_out, out.j[1].data() + k_out, out.j[2].data() + k_out,
                          out.j[3].data() + k_out, out.j[4].data() + k_out, out.j[5].data() + k_out);
    std::int32_t* pt = out.point.data() + k_out;
    for (int k = 0; k < q; ++k) pt[k] = static_cast<std::int32_t>(s) + idx[k];
    k_out += q;
  }
  return k_out - out_begin;
}

}  // namespace

std::size_t PhotometricResidual::evaluate(const LevelContext& c, const Eigen::Matrix3f& R, const Eigen::Vector3f& t,
                                          std::size_t begin, std::size_t end, ResidualBuffer& out,
                                          std::size_t out_begin) const {
  return evaluateBlocked<false>(c, R, t, begin, end, out, out_begin);
}

std::size_t DepthResidual::evaluate(const LevelContext& c, const Eigen::Matrix3f& R, const Eigen::Vector3f& t,
                                    std::size_t begin, std::size_t end, ResidualBuffer& out,
                                    std::size_t out_begin) const {
  return evaluateBlocked<true>(c, R, t, begin, end, out, out_begin);
}

}  // namespace densevo
