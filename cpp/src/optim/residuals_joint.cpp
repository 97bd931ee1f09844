/// @file residuals_joint.cpp
/// The passes of the bivariate Student-t model of the joint photometric + depth residual (see
/// residuals_joint.hpp). The term's rows are evaluated by the dispatched kernels of
/// residuals.cpp, with the single terms' warp and lookups.
#include "densevo/optim/residuals_joint.hpp"

#include "densevo/optim/accumulate.hpp"
#include "densevo/robust/robust.hpp"
#include "densevo/simd/dispatch.hpp"
#include "densevo/simd/simd.hpp"

#include <stdint.h>
#include <string.h>

#include <algorithm>
#include <cmath>

#include "bivariate_kernels.hpp"

#define DENSEVO_ROWS_NAMESPACE generic
#include "bivariate_rows.inc"
#undef DENSEVO_ROWS_NAMESPACE

namespace densevo {
namespace {

/// The three passes of the bivariate t (bivariate_rows.inc; the generic set is that source
/// compiled for the build's baseline).
const simd::Kernel<kernels::BivariateScalePassFn> kBivariateScalePass{
    &kernels::generic::bivariateScalePass, DENSEVO_AVX2_KERNEL(kernels::avx2::bivariateScalePass)};
const simd::Kernel<kernels::BivariateLogSumFn> kBivariateLogSum{
    &kernels::generic::bivariateLogSum, DENSEVO_AVX2_KERNEL(kernels::avx2::bivariateLogSum)};
const simd::Kernel<kernels::BivariateWeighFn> kBivariateWeigh{&kernels::generic::bivariateWeigh,
                                                              DENSEVO_AVX2_KERNEL(kernels::avx2::bivariateWeigh)};

}  // namespace

// ---- The bivariate t -------------------------------------------------------------------------

Whitening whitening(const BivariateScale& s) {
  Whitening W;
  W.a1 = static_cast<float>(1.0 / std::sqrt(s.ii));
  if (!s.depth) {
    W.a = W.a1;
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

void bivariateScalePass(const float* rI, const float* rZ, std::size_t n, const Whitening& W, float nu, double out[4]) {
  kBivariateScalePass.get()(rI, rZ, n, W.a, W.b, W.c, nu, nu + W.dof, W.dof > 1, out);
}

double bivariateCost(const float* rI, const float* rZ, std::size_t n, const Whitening& W, float nu,
                     double term_weight) {
  double s[2];
  kBivariateLogSum.get()(rI, rZ, n, W.a, W.b, W.c, W.a1, 1.f / nu, s);
  return 0.5 * ((nu + W.dof) * s[0] + (nu + 1.f) * s[1]) * term_weight;
}

void accumulateBivariate(const float* rI, const float* const* JI, const float* rZ, const float* const* JZ,
                         std::size_t n, const Whitening& W, float nu, double term_weight, NormalEquations& ne,
                         const float* i1) {
  constexpr std::size_t kBlock = 1024;
  const float num = nu + W.dof, tw = static_cast<float>(term_weight);
  const bool two = W.dof > 1;
  const kernels::BivariateWeighFn weigh = kBivariateWeigh.get();
  alignas(64) float w[kBlock], wr1[kBlock], wr2[kBlock], w2[kBlock], w1[kBlock];
  alignas(64) float G1[6][kBlock], G2[6][kBlock];
  for (std::size_t s = 0; s < n; s += kBlock) {
    const std::size_t m = std::min(kBlock, n - s);
    const float* x = rI + s;
    const float* y = rZ + s;
    // The weights and the whitened Jacobian rows G1 = a J_I + b J_Z, G2 = c J_Z (G1 in the scaled
    // form of bivariate_kernels.hpp with the brightness rows).
    const float* ji[6] = {JI[0] + s, JI[1] + s, JI[2] + s, JI[3] + s, JI[4] + s, JI[5] + s};
    const float* jz[6] = {JZ[0] + s, JZ[1] + s, JZ[2] + s, JZ[3] + s, JZ[4] + s, JZ[5] + s};
    weigh(x, y, ji, jz, m, W.a, W.b, W.c, W.a1, nu, num, nu + 1.f, tw, w, wr1, wr2, &G1[0][0], &G2[0][0], kBlock,
          i1 ? w1 : nullptr);
    float packed[27] = {};
    const float* J1[6] = {G1[0], G1[1], G1[2], G1[3], G1[4], G1[5]};
    accumulateWeightedBlock(i1 ? w1 : w, wr1, J1, m, packed);
    if (i1) {
      float packed_ab[17] = {};
      accumulateWeightedBrightnessBlock(w1, wr1, J1, i1 + s, m, packed_ab);
      ne.addBrightnessPacked(packed_ab);
    }
    if (two) {
      // The second whitened row is zero without a depth row: where most pairs have none
      // (joint_depth_stride), the rows that have one are moved to the front first.
      std::size_t m2 = 0;
      for (std::size_t i = 0; i < m; ++i) m2 += y[i] == y[i];
      if (2 * m2 < m) {
        std::size_t k = 0;
        for (std::size_t i = 0; i < m; ++i) {
          if (!(y[i] == y[i])) continue;
          w2[k] = w[i];
          wr2[k] = wr2[i];
          for (int d = 0; d < 6; ++d) G2[d][k] = G2[d][i];
          ++k;
        }
        const float* J2[6] = {G2[0], G2[1], G2[2], G2[3], G2[4], G2[5]};
        accumulateWeightedBlock(w2, wr2, J2, m2, packed);
      } else {
        const float* J2[6] = {G2[0], G2[1], G2[2], G2[3], G2[4], G2[5]};
        accumulateWeightedBlock(w, wr2, J2, m, packed);
      }
    }
    ne.addPacked(packed, bivariateCost(x, y, m, W, nu, term_weight), m);
  }
}

void bivariateScoreWeights(const float* rI, const float* rZ, std::size_t n, const Whitening& W, float nu,
                           double term_weight, float* gI, float* gZ) {
  // Sigma^-1 r = L e = (a e1, b e1 + c e2); without a depth row (r_Z NaN) the marginal's
  // a1^2 r_I and 0.
  const float a = W.a, b = W.b, c = W.c, num = nu + W.dof, tw = static_cast<float>(term_weight);
  const bool two = W.dof > 1;
  for (std::size_t i = 0; i < n; ++i) {
    const float z = rZ[i];
    if (two && !(z == z)) {
      const float e1 = W.a1 * rI[i];
      gI[i] = tw * (nu + 1.f) / (nu + e1 * e1) * W.a1 * e1;
      gZ[i] = 0.f;
      continue;
    }
    const float y = z == z ? z : 0.f;
    const float e1 = a * rI[i] + b * y, e2 = c * y;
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

/// Aitken's delta-squared extrapolation of one entry from three successive iterates x0, x1, x2
/// (see iterateStudentTScale); false unless the sequence contracts (|d2| < |d1|) to a finite
/// value.
bool aitken(double x0, double x1, double x2, double& out) {
  const double d1 = x1 - x0, d2 = x2 - x1;
  if (!(std::abs(d2) < std::abs(d1))) return false;
  out = x2 - d2 * d2 / (d2 - d1);
  return std::isfinite(out);
}

}  // namespace

BivariateScale iterateBivariateScale(std::size_t n, BivariateScale start, const BivariateScaleOptions& o,
                                     const std::function<void(const Whitening&, double*)>& pass) {
  BivariateScale s = floored(start, o);
  if (n == 0 || !s.valid()) return s;
  // As the univariate iteration: the entries converge linearly, by a nearly constant factor
  // per pass (about 0.5 on the residuals of fr1 pairs), so every second pass extrapolates them
  // by Aitken's delta-squared; the stopping rule is that of the plain passes.
  BivariateScale before;
  bool have_before = false;  // `before` is the iterate before s since the last extrapolation
  for (int it = 0; it < o.max_iterations; ++it) {
    double sums[4];
    pass(whitening(s), sums);
    // The parameter-expanded step Sigma' = sum w r r^T / sum w (Kent, Tyler, Vardi 1994; Liu,
    // Rubin, Wu 1998): the same fixed point as 1/n sum w r r^T -- there the mean weight is 1,
    // since w (nu + d) = nu + p with d = r^T Sigma^-1 r and 1/n sum w d = p.
    const double norm = sums[3] > 0 ? 1.0 / sums[3] : 1.0 / static_cast<double>(n);
    BivariateScale next = s;
    next.ii = sums[0] * norm;
    next.iz = s.depth ? sums[1] * norm : 0.0;
    next.zz = s.depth ? sums[2] * norm : 0.0;
    next = floored(next, o);
    const double dii = std::abs(next.ii - s.ii) / s.ii;
    const double dzz = next.depth && s.depth ? std::abs(next.zz - s.zz) / s.zz : 0.0;
    const double diz = next.depth && s.depth ? std::abs(next.iz - s.iz) / std::sqrt(s.ii * s.zz) : 0.0;
    const bool dropped = s.depth != next.depth;
    // Entries of the variances: a relative change of 1e-3 in sigma^2 changes the weights by
    // less than 0.1 %.
    if (!dropped && std::max({dii, dzz, diz}) < o.tolerance) {
      s = next;
      break;
    }
    if (have_before && !dropped && before.depth == s.depth) {
      BivariateScale x = next;
      bool ok = aitken(before.ii, s.ii, next.ii, x.ii) && x.ii > 0;
      if (ok && next.depth) {
        ok = aitken(before.zz, s.zz, next.zz, x.zz) && x.zz > 0;
        double iz;  // the correlation entry only where it contracts too
        if (ok && aitken(before.iz, s.iz, next.iz, iz)) x.iz = iz;
      }
      if (ok) {
        x = floored(x, o);
        if (x.valid() && x.depth == next.depth) {
          s = x;
          have_before = false;
          continue;
        }
      }
    }
    before = s;
    have_before = !dropped;
    s = next;
  }
  return s;
}

BivariateScale bivariateScaleStart(const float* rI, std::size_t n, const float* rZ, std::size_t nz,
                                   const BivariateScaleOptions& o, std::vector<float>& scratch) {
  // The univariate t's start for each row: the MAD of an evenly strided subsample (a start of
  // the fixed-point iteration needs no exact median).
  BivariateScale s;
  if (n == 0) return floored(s, o);
  const double si = studentTScaleStart(rI, n, scratch), sz = studentTScaleStart(rZ, nz, scratch);
  s.ii = si * si;
  s.zz = sz * sz;
  s.iz = 0;
  return floored(s, o);
}

}  // namespace densevo
