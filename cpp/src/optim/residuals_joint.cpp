/// @file residuals_joint.cpp
/// The joint photometric + depth residual and the passes of its bivariate Student-t model
/// (see residuals_joint.hpp).
#include "densevo/optim/residuals_joint.hpp"

#include "densevo/optim/accumulate.hpp"
#include "densevo/robust/robust.hpp"

#include <algorithm>
#include <cmath>

namespace densevo {
namespace {

/// Bilinear lookup of the four channels of a Texel4 image at (x, y), inside the image (the
/// portable lookup of image.hpp; the term is opt-in, its lookups are not yet a dispatched kernel).
inline void lookupTexel(const ImageView<const Texel4>& img, float x, float y, float* out) {
  interpolateBilinear4(img, x, y, out);
}

/// One row (photometric, or depth with kDepth) of q valid points: residual and Jacobian from the
/// warped point p, the reference point P, the sample S0 and its gradient (SU, SV) scaled by the
/// focal lengths. With c = (g_u / p_z, g_v / p_z, -(g_u p_x + g_v p_y) / p_z^2), the
/// photometric row has a = -c, the depth row a = c - e_z; J = [R^T a; P x R^T a]
/// (residuals.hpp). Separate restrict pointers, so that the loop vectorises.
template <bool kDepth>
void rowJacobians(int q, const float* __restrict Rm, const float* __restrict X, const float* __restrict Y,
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
    const float c0 = gu * iz, c1 = gv * iz, c2 = -(gu * PX[k] + gv * PY[k]) * iz * iz;
    float a0, a1, a2;
    if (kDepth) {
      a0 = c0;
      a1 = c1;
      a2 = c2 - 1.f;
      outr[k] = S0[k] - PZ[k];
    } else {
      a0 = -c0;
      a1 = -c1;
      a2 = -c2;
      outr[k] = I1[k] - S0[k];
    }
    const float b0 = r00 * a0 + r10 * a1 + r20 * a2;
    const float b1 = r01 * a0 + r11 * a1 + r21 * a2;
    const float b2 = r02 * a0 + r12 * a1 + r22 * a2;
    const float x = X[k], y = Y[k], z = Z[k];
    j0[k] = b0;
    j1[k] = b1;
    j2[k] = b2;
    j3[k] = y * b2 - z * b1;
    j4[k] = z * b0 - x * b2;
    j5[k] = x * b1 - y * b0;
  }
}

}  // namespace

std::size_t PhotometricDepthResidual::evaluate(const LevelContext& c, const Eigen::Matrix3f& R,
                                               const Eigen::Vector3f& t, std::size_t begin, std::size_t end,
                                               ResidualBuffer& out, std::size_t out_begin) const {
  ResidualBuffer* bufs[2] = {&out, nullptr};
  return evaluateRows(c, R, t, begin, end, bufs, out_begin);
}

std::size_t PhotometricDepthResidual::evaluateRows(const LevelContext& c, const Eigen::Matrix3f& R,
                                                   const Eigen::Vector3f& t, std::size_t begin, std::size_t end,
                                                   ResidualBuffer* const* out, std::size_t out_begin) const {
  // One pass over the points, in blocks: warp and projection (vectorised), then for the points
  // inside the image both lookups (intensity and depth texels at the same sub-pixel position),
  // then both rows (vectorised). The warp, the projection and the bookkeeping are shared, which
  // is what two separate terms would each pay.
  constexpr int kBlock = 128;
  const ReferencePoints& ref = *c.ref;
  const ImageView<const Texel4> img = c.cur_intensity->view();
  const ImageView<const Texel4> dep = c.cur_depth->view();
  const float umax = static_cast<float>(img.width - 2), vmax = static_cast<float>(img.height - 2);
  const float r00 = R(0, 0), r01 = R(0, 1), r02 = R(0, 2), r10 = R(1, 0), r11 = R(1, 1), r12 = R(1, 2);
  const float r20 = R(2, 0), r21 = R(2, 1), r22 = R(2, 2);
  const float t0 = t(0), t1 = t(1), t2 = t(2);
  const float Rm[9] = {r00, r01, r02, r10, r11, r12, r20, r21, r22};
  const float fx = c.fx, fy = c.fy, cx = c.cx, cy = c.cy, zmin = c.min_depth;
  ResidualBuffer& o0 = *out[0];
  ResidualBuffer* o1 = out[1];
  std::size_t k_out = out_begin;

  alignas(64) float U[kBlock], V[kBlock], PX[kBlock], PY[kBlock], PZ[kBlock];
  alignas(64) int valid[kBlock];
  alignas(64) int idx[kBlock];
  alignas(64) float SI[kBlock], SIU[kBlock], SIV[kBlock], SZ[kBlock], SZU[kBlock], SZV[kBlock];
  alignas(64) float CX[kBlock], CY[kBlock], CZ[kBlock], CPX[kBlock], CPY[kBlock], CPZ[kBlock], CI[kBlock];

  for (std::size_t s = begin; s < end; s += kBlock) {
    const int n = static_cast<int>(std::min<std::size_t>(kBlock, end - s));
    const float* X = ref.x.data() + s;
    const float* Y = ref.y.data() + s;
    const float* Z = ref.z.data() + s;
    const float* I1 = ref.intensity.data() + s;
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
    int q = 0;
    for (int k = 0; k < m; ++k) {
      const int l = idx[k];
      alignas(16) float zs[4];
      lookupTexel(dep, U[l], V[l], zs);
      if (!(std::isfinite(zs[0]) && std::isfinite(zs[1]) && std::isfinite(zs[2]))) continue;
      alignas(16) float is[4];
      lookupTexel(img, U[l], V[l], is);
      idx[q] = l;
      SI[q] = is[0];
      SIU[q] = is[1] * fx;
      SIV[q] = is[2] * fy;
      SZ[q] = zs[0];
      SZU[q] = zs[1] * fx;
      SZV[q] = zs[2] * fy;
      CX[q] = X[l];
      CY[q] = Y[l];
      CZ[q] = Z[l];
      CPX[q] = PX[l];
      CPY[q] = PY[l];
      CPZ[q] = PZ[l];
      CI[q] = I1[l];
      ++q;
    }
    rowJacobians<false>(q, Rm, CX, CY, CZ, CPX, CPY, CPZ, CI, SI, SIU, SIV, o0.r.data() + k_out,
                        o0.j[0].data() + k_out, o0.j[1].data() + k_out, o0.j[2].data() + k_out,
                        o0.j[3].data() + k_out, o0.j[4].data() + k_out, o0.j[5].data() + k_out);
    if (o1)
      rowJacobians<true>(q, Rm, CX, CY, CZ, CPX, CPY, CPZ, CI, SZ, SZU, SZV, o1->r.data() + k_out,
                         o1->j[0].data() + k_out, o1->j[1].data() + k_out, o1->j[2].data() + k_out,
                         o1->j[3].data() + k_out, o1->j[4].data() + k_out, o1->j[5].data() + k_out);
    std::int32_t* pt = o0.point.data() + k_out;
    for (int k = 0; k < q; ++k) pt[k] = static_cast<std::int32_t>(s) + idx[k];
    if (o1) std::copy_n(pt, q, o1->point.data() + k_out);
    k_out += q;
  }
  return k_out - out_begin;
}

// ---- The bivariate t -------------------------------------------------------------------------

Whitening whitening(const BivariateScale& s) {
  Whitening W;
  if (!s.depth) {
    W.a = static_cast<float>(1.0 / std::sqrt(s.ii));
    W.dof = 1;
    return W;
  }
  // Sigma^-1 = [[zz, -iz], [-iz, ii]] / det = L L^T with L = [[a, 0], [b, c]]:
  // a^2 = zz / det, a b = -iz / det, b^2 + c^2 = ii / det, hence c = 1 / sqrt(zz).
  const double det = s.ii * s.zz - s.iz * s.iz;
  const double a = std::sqrt(s.zz / det);
  W.a = static_cast<float>(a);
  W.b = static_cast<float>(-s.iz / det / a);
  W.c = static_cast<float>(1.0 / std::sqrt(s.zz));
  W.dof = 2;
  return W;
}

BivariateScale discountDepth(BivariateScale s, double k) {
  if (!s.depth || k == 1.0) return s;
  s.zz /= k;
  s.iz /= std::sqrt(k);
  return s;
}

void bivariateScalePass(const float* rI, const float* rZ, std::size_t n, const Whitening& W, float nu, double out[3]) {
  constexpr int L = 16;
  const float a = W.a, b = W.b, c = W.c, num = nu + W.dof;
  double sii = 0, siz = 0, szz = 0;
  std::size_t i = 0;
  while (i < n) {
    // Blocks of at most 1024 pairs summed in float lanes, then in double.
    const std::size_t e = std::min(n, i + 1024);
    alignas(64) float lii[L] = {}, liz[L] = {}, lzz[L] = {};
    for (; i + L <= e; i += L) {
      for (int l = 0; l < L; ++l) {
        const float x = rI[i + l], y = rZ[i + l];
        const float e1 = a * x + b * y, e2 = c * y;
        const float w = num / (nu + e1 * e1 + e2 * e2);
        lii[l] += w * x * x;
        liz[l] += w * x * y;
        lzz[l] += w * y * y;
      }
    }
    for (; i < e; ++i) {
      const float x = rI[i], y = rZ[i];
      const float e1 = a * x + b * y, e2 = c * y;
      const float w = num / (nu + e1 * e1 + e2 * e2);
      lii[0] += w * x * x;
      liz[0] += w * x * y;
      lzz[0] += w * y * y;
    }
    for (int l = 0; l < L; ++l) {
      sii += lii[l];
      siz += liz[l];
      szz += lzz[l];
    }
  }
  out[0] = sii;
  out[1] = siz;
  out[2] = szz;
}

double bivariateCost(const float* rI, const float* rZ, std::size_t n, const Whitening& W, float nu,
                     double term_weight) {
  constexpr int L = 16;
  const float a = W.a, b = W.b, c = W.c, inv_nu = 1.f / nu;
  alignas(64) float lanes[L] = {};
  std::size_t i = 0;
  for (; i + L <= n; i += L)
    for (int l = 0; l < L; ++l) {
      const float x = rI[i + l], y = rZ[i + l];
      const float e1 = a * x + b * y, e2 = c * y;
      lanes[l] += kernels::logAtLeastOne(1.f + (e1 * e1 + e2 * e2) * inv_nu);  // vectorises
    }
  double s = 0;
  for (int l = 0; l < L; ++l) s += lanes[l];
  for (; i < n; ++i) {
    const float x = rI[i], y = rZ[i];
    const float e1 = a * x + b * y, e2 = c * y;
    s += kernels::logAtLeastOne(1.f + (e1 * e1 + e2 * e2) * inv_nu);
  }
  return 0.5 * (nu + W.dof) * s * term_weight;
}

void accumulateBivariate(const float* rI, const float* const* JI, const float* rZ, const float* const* JZ,
                         std::size_t n, const Whitening& W, float nu, double term_weight, NormalEquations& ne) {
  constexpr std::size_t kBlock = 1024;
  const float a = W.a, b = W.b, c = W.c, num = nu + W.dof, tw = static_cast<float>(term_weight);
  const bool two = W.dof > 1;
  alignas(64) float w[kBlock], wr1[kBlock], wr2[kBlock];
  alignas(64) float G1[6][kBlock], G2[6][kBlock];
  for (std::size_t s = 0; s < n; s += kBlock) {
    const std::size_t m = std::min(kBlock, n - s);
    const float* x = rI + s;
    const float* y = rZ + s;
    for (std::size_t i = 0; i < m; ++i) {  // vectorises
      const float e1 = a * x[i] + b * y[i], e2 = c * y[i];
      const float wi = tw * num / (nu + e1 * e1 + e2 * e2);
      w[i] = wi;
      wr1[i] = wi * e1;
      wr2[i] = wi * e2;
    }
    // Whitened Jacobian rows: G1 = a J_I + b J_Z, G2 = c J_Z.
    for (int k = 0; k < 6; ++k) {
      const float* __restrict ji = JI[k] + s;
      const float* __restrict jz = JZ[k] + s;
      float* __restrict g1 = G1[k];
      float* __restrict g2 = G2[k];
      for (std::size_t i = 0; i < m; ++i) {
        g1[i] = a * ji[i] + b * jz[i];
        g2[i] = c * jz[i];
      }
    }
    float packed[27] = {};
    const float* J1[6] = {G1[0], G1[1], G1[2], G1[3], G1[4], G1[5]};
    accumulateWeightedBlock(w, wr1, J1, m, packed);
    if (two) {
      const float* J2[6] = {G2[0], G2[1], G2[2], G2[3], G2[4], G2[5]};
      accumulateWeightedBlock(w, wr2, J2, m, packed);
    }
    ne.addPacked(packed, bivariateCost(x, y, m, W, nu, term_weight), m);
  }
}

void bivariateScoreWeights(const float* rI, const float* rZ, std::size_t n, const Whitening& W, float nu,
                           double term_weight, float* gI, float* gZ) {
  // Sigma^-1 r = L e = (a e1, b e1 + c e2).
  const float a = W.a, b = W.b, c = W.c, num = nu + W.dof, tw = static_cast<float>(term_weight);
  for (std::size_t i = 0; i < n; ++i) {
    const float e1 = a * rI[i] + b * rZ[i], e2 = c * rZ[i];
    const float wi = tw * num / (nu + e1 * e1 + e2 * e2);
    gI[i] = wi * a * e1;
    gZ[i] = wi * (b * e1 + c * e2);
  }
}

namespace {

BivariateScale floored(BivariateScale s, const BivariateScaleOptions& o) {
  const double min_ii = static_cast<double>(o.min_sigma_i) * o.min_sigma_i;
  s.ii = std::max(s.ii, min_ii);
  if (s.depth && !(s.zz >= static_cast<double>(o.min_informative_z) * o.min_informative_z)) {
    s.depth = false;
  }
  if (!s.depth) {
    s.iz = 0;
    s.zz = 0;
    return s;
  }
  // Keep Sigma positive definite (|correlation| <= 0.99).
  const double lim = 0.99 * std::sqrt(s.ii * s.zz);
  s.iz = std::clamp(s.iz, -lim, lim);
  return s;
}

}  // namespace

BivariateScale iterateBivariateScale(std::size_t n, BivariateScale start, const BivariateScaleOptions& o,
                                     const std::function<void(const Whitening&, double*)>& pass) {
  BivariateScale s = floored(start, o);
  if (n == 0 || !s.valid()) return s;
  for (int it = 0; it < o.max_iterations; ++it) {
    double sums[3];
    pass(whitening(s), sums);
    BivariateScale next = s;
    next.ii = sums[0] / static_cast<double>(n);
    next.iz = s.depth ? sums[1] / static_cast<double>(n) : 0.0;
    next.zz = s.depth ? sums[2] / static_cast<double>(n) : 0.0;
    next = floored(next, o);
    const double dii = std::abs(next.ii - s.ii) / s.ii;
    const double dzz = next.depth && s.depth ? std::abs(next.zz - s.zz) / s.zz : 0.0;
    const double diz = next.depth && s.depth ? std::abs(next.iz - s.iz) / std::sqrt(s.ii * s.zz) : 0.0;
    const bool dropped = s.depth != next.depth;
    s = next;
    // Entries of the variances: a relative change of 1e-3 in sigma^2 changes the weights by
    // less than 0.1 %.
    if (!dropped && std::max({dii, dzz, diz}) < o.tolerance) break;
  }
  return s;
}

BivariateScale bivariateScaleStart(const float* rI, const float* rZ, std::size_t n, const BivariateScaleOptions& o,
                                   std::vector<float>& scratch) {
  BivariateScale s;
  auto mad = [&](const float* r) {
    scratch.resize(n);
    for (std::size_t i = 0; i < n; ++i) scratch[i] = std::abs(r[i]);
    auto mid = scratch.begin() + static_cast<std::ptrdiff_t>(n / 2);
    std::nth_element(scratch.begin(), mid, scratch.end());
    return 1.4826 * static_cast<double>(*mid);
  };
  if (n == 0) return floored(s, o);
  const double si = mad(rI), sz = mad(rZ);
  s.ii = si * si;
  s.zz = sz * sz;
  s.iz = 0;
  return floored(s, o);
}

}  // namespace densevo
