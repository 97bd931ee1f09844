/// @file residuals_joint.hpp
/// The combined photometric + depth error of Kerl, Sturm, Cremers, "Dense Visual SLAM for
/// RGB-D Cameras", IROS 2013 (DVO-SLAM): every reference point gives the residual pair
/// r = (r_I, r_Z) -- the photometric residual of PhotometricResidual and the geometric one of
/// DepthResidual, evaluated in one pass over the points -- and the pairs follow a bivariate
/// Student-t distribution with nu degrees of freedom and a 2x2 scale matrix Sigma estimated
/// jointly with the motion. Its IRLS weights (IROS 2013, Sec. III-B) are
///   w_i = (nu + 2) / (nu + r_i^T Sigma^-1 r_i),
/// and Sigma is the fixed point of Sigma = 1/n sum_i w_i r_i r_i^T. The normal equations are
///   H = sum_i w_i J_i^T Sigma^-1 J_i,  b = sum_i w_i J_i^T Sigma^-1 r_i,
/// with J_i the 2x6 Jacobian of the pair. No hand-set relative weight of the two residuals:
/// Sigma weighs them (and their correlation) by what the data show.
///
/// The passes work on whitened rows: with Sigma^-1 = L L^T (L lower triangular),
/// e = L^T r and G = L^T J, so that r^T Sigma^-1 r = |e|^2 and J^T Sigma^-1 J = G^T G.
#pragma once

#include "densevo/optim/normal_equations.hpp"
#include "densevo/optim/residuals.hpp"

#include <cstddef>
#include <functional>

namespace densevo {

/// The joint photometric + depth residual (see the file comment). Row 0 is r_I = I1 - I2(pi(p)),
/// row 1 is r_Z = Z2(pi(p)) - p_z; a point is valid when its warped pixel lies inside the
/// image. Its depth row is defined when the current depth and its gradient are defined at the
/// four pixels of the lookup, the depth's slope |dZ/du| f / Z and |dZ/dv| f / Z is at most
/// `max_slope` (0: no limit) and the point's index is a multiple of `stride`; otherwise row 1 holds
/// r_Z = NaN and a zero Jacobian, and the point counts under the marginal of its photometric row
/// (a univariate t with scale Sigma_II). The points are the photometric term's (no extra points
/// are selected for the depth row).
class PhotometricDepthResidual final : public ResidualTerm {
 public:
  explicit PhotometricDepthResidual(int stride = 1, float max_slope = 0.f) : stride_(stride), max_slope_(max_slope) {}
  const char* name() const override { return "photometric_depth"; }
  int rows() const override { return 2; }
  bool photometricRow() const override { return true; }
  /// Row 0 only (the photometric residuals of the points where both rows are valid).
  std::size_t evaluate(const LevelContext& ctx, const Eigen::Matrix3f& R, const Eigen::Vector3f& t,
                       std::size_t begin, std::size_t end, ResidualBuffer& out,
                       std::size_t out_begin) const override;
  /// Both rows; out[1] may be nullptr (then as evaluate).
  std::size_t evaluateRows(const LevelContext& ctx, const Eigen::Matrix3f& R, const Eigen::Vector3f& t,
                           std::size_t begin, std::size_t end, ResidualBuffer* const* out,
                           std::size_t out_begin) const override;

 private:
  int stride_;
  float max_slope_;
};

/// The scale matrix Sigma = [[ii, iz], [iz, zz]] of the bivariate t. With `depth` false the
/// depth row carries no information (its scale collapsed: both frames hold the same depth
/// image) and only r_I counts, as a univariate t with scale ii.
struct BivariateScale {
  double ii = 0, iz = 0, zz = 0;
  bool depth = true;
  bool valid() const { return ii > 0 && (!depth || (zz > 0 && ii * zz - iz * iz > 0)); }
};

/// The whitening e = L^T r: e1 = a r_I + b r_Z, e2 = c r_Z, with Sigma^-1 = L L^T, and the
/// dimension `dof` of the residual (2, or 1 without the depth row: then b = c = 0).
struct Whitening {
  float a = 0, b = 0, c = 0;
  float dof = 2;
  /// The marginal of the photometric row, for the pairs without a depth row (r_Z NaN):
  /// e1 = a1 r_I with a1 = 1 / sqrt(ii), e2 = 0, one degree of freedom.
  float a1 = 0;
};
/// Precondition: s.valid().
Whitening whitening(const BivariateScale& s);

/// Sigma with the information of the depth row scaled by k (> 0): zz / k, iz / sqrt(k).
BivariateScale discountDepth(BivariateScale s, double k);

/// A pair without a depth row has r_Z = NaN (PhotometricDepthResidual) and, while the depth
/// row is in use (W.dof = 2), counts under the marginal of its photometric row in the passes
/// below: e1 = a1 r_I, e2 = 0, nu + 1 in its weight and cost, no part in the Sigma update.

/// Sums over the n pairs with a depth row (all of them when W.dof = 1) of w_i r_i r_i^T at the
/// whitening W (w_i = (nu + dof) / (nu + |e_i|^2)) and of the weights: out = (sum w r_I^2,
/// sum w r_I r_Z, sum w r_Z^2, sum w).
void bivariateScalePass(const float* rI, const float* rZ, std::size_t n, const Whitening& W, float nu, double out[4]);

/// Robust cost term_weight * sum_i (nu + dof_i) / 2 * log(1 + |e_i|^2 / nu), the negative
/// log-likelihood of the t up to terms that depend on Sigma only (dof_i = 1 for a pair without
/// a depth row).
double bivariateCost(const float* rI, const float* rZ, std::size_t n, const Whitening& W, float nu,
                     double term_weight);

/// Adds to `ne` H += tw sum w_i G_i^T G_i, b += tw sum w_i G_i^T e_i, cost += bivariateCost,
/// count += n, over the pairs with Jacobian columns JI[0..5], JZ[0..5]. With i1 (the reference
/// intensities of the pairs) also the brightness rows of the photometric row
/// (normal_equations.hpp): d e1 / d(gain, offset) = a_i (I1, 1).
void accumulateBivariate(const float* rI, const float* const* JI, const float* rZ, const float* const* JZ,
                         std::size_t n, const Whitening& W, float nu, double term_weight, NormalEquations& ne,
                         const float* i1 = nullptr);

/// Score weights: the score of pair i, tw w_i J_i^T Sigma^-1 r_i, is gI[i] J_I,i + gZ[i] J_Z,i.
void bivariateScoreWeights(const float* rI, const float* rZ, std::size_t n, const Whitening& W, float nu,
                           double term_weight, float* gI, float* gZ);

/// Options of the fixed-point iteration of Sigma.
struct BivariateScaleOptions {
  float nu = 5.f;
  float tolerance = 1e-3f;   ///< relative change of the entries that ends the iteration
  int max_iterations = 20;
  float min_sigma_i = 1e-4f;       ///< floor of sqrt(ii)
  float min_informative_z = 1e-4f; ///< sqrt(zz) below this: the depth row is dropped
};

/// The fixed point Sigma = 1/n sum_i w_i r_i r_i^T (the maximum-likelihood scale), iterated from
/// `start` (valid) as Sigma' = sum_i w_i r_i r_i^T / sum_i w_i, which has the same fixed point
/// and converges faster; `pass(W, out)` forms the four sums of bivariateScalePass over all n
/// pairs at W.
BivariateScale iterateBivariateScale(std::size_t n, BivariateScale start, const BivariateScaleOptions& o,
                                     const std::function<void(const Whitening&, double*)>& pass);

/// A robust start of the iteration: diag(s_I^2, s_Z^2), floored, with s the start of the
/// univariate t of each row (studentTScaleStart: 1.4826 MAD of an evenly strided subsample of at
/// most 1024 residuals, or the mean |r| when that is 0): s_I over the n photometric rows rI, s_Z
/// over the nz depth rows rZ of the pairs that have one (no NaN). `scratch` is working memory.
BivariateScale bivariateScaleStart(const float* rI, std::size_t n, const float* rZ, std::size_t nz,
                                   const BivariateScaleOptions& o, std::vector<float>& scratch);

}  // namespace densevo
