/// @file covariance.hpp
/// The spatial HAC ("sandwich") estimate of the pose covariance: the score covariance
/// M = sum_ij k_ij g_i g_j^T of the residual terms, with Sigma = H^-1 M H^-1.
#pragma once

#include "densevo/odometry/frame.hpp"
#include "densevo/optim/accumulate.hpp"
#include "densevo/optim/residuals.hpp"
#include "densevo/robust/robust.hpp"

#include <Eigen/Core>

#include <cstdint>
#include <vector>

namespace densevo {

/// One residual term's part of the scores: its buffer with the chunk segments of the last
/// evaluation (counts[k] residuals from chunks.begin[k]), its scale, weight function and weight.
struct ScoreTerm {
  const ResidualBuffer* buf = nullptr;
  const std::size_t* counts = nullptr;
  float sigma = 1.f;
  RobustWeight weight;
  double term_weight = 1.0;
  /// Precomputed score weights (the factor of J_i in g_i, per residual, at the residual's
  /// position) instead of term_weight w(r / sigma) r / sigma^2; `pending` then does not apply.
  const float* weighted = nullptr;
};

/// Working memory of scoreCovariance, reused between calls (sized for the largest level seen;
/// pixel_index is -1 everywhere between calls).
struct CovarianceWorkspace {
  std::vector<float> score_field;         ///< per-slot score, 8 floats each (6 + padding)
  std::vector<float> weighted;            ///< w_i r_i / sigma^2 per residual
  std::vector<std::int32_t> pixel_index;  ///< pixel -> slot of the point with a score there
};

/// Score covariance of the right increment, a spatial HAC estimate: the scores
/// g_i = term_weight w(r_i / sigma) r_i J_i^T / sigma^2 of neighbouring pixels are correlated
/// (interpolation, gradients, depth noise entering through the warp), so
///   M = sum_ij k_ij g_i g_j^T,  k_ij = k(u_i - u_j) k(v_i - v_j),  k(d) = 1 - |d| / (R + 1)
/// for |d| <= R (Bartlett weights over a (2R+1)^2 window; Conley 1999), with i, j the
/// reference points of `pts` at their pixels (u, v). The pose covariance is H^-1 M H^-1.
///
/// With several terms, the scores of one point are summed over the terms (terms[0] first).
/// `pending` (6 floats or nullptr) is a step taken after the evaluation: the residuals used are
/// then r + J pending. The sum over i is estimated from an evenly spaced subset of at most
/// 3000 points with a score, scaled by (all / subset); below that every point is a centre and
/// M is exact up to float rounding. Radius 1..8; width x height is the image of the level.
Eigen::Matrix<double, 6, 6> scoreCovariance(const ReferencePoints& pts, int width, int height, const Chunks& chunks,
                                            const std::vector<ScoreTerm>& terms, const float* pending, int radius,
                                            CovarianceWorkspace& ws);

}  // namespace densevo
