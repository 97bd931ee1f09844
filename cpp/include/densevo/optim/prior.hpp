/// @file prior.hpp
/// The Gaussian motion prior of the alignment (MAP estimation): a Gaussian on the right
/// increment from the prior mean, cost 1/2 e^T Lambda e with e = log(T_prior^-1 T).
#pragma once

#include "densevo/lie/se3.hpp"

#include <Eigen/Core>

namespace densevo {

/// Prior on the right increment: e = log(T_prior^-1 T), cost 1/2 e^T Lambda e, with
/// de/d(delta) = J_r^-1(e) (right Jacobian inverse) for T exp(delta).
struct MotionPrior {
  bool active = false;              ///< Lambda != 0
  SE3d mean_inv;                    ///< T_prior^-1
  Eigen::Matrix<double, 6, 6> info = Eigen::Matrix<double, 6, 6>::Zero();  ///< Lambda

  MotionPrior() = default;
  MotionPrior(const SE3d& mean, const Eigen::Matrix<double, 6, 6>& information)
      : active(!information.isZero(0.0)), mean_inv(mean.inverse()), info(information) {}

  /// 1/2 e^T Lambda e at T (0 when inactive).
  double cost(const SE3d& T) const {
    if (!active) return 0;
    const Eigen::Matrix<double, 6, 1> e = (mean_inv * T).log();
    return 0.5 * e.dot(info * e);
  }
  /// Adds the prior's Gauss-Newton terms at T: H += J^T Lambda J, g += J^T Lambda e, with
  /// J = J_r^-1(e).
  void add(const SE3d& T, Eigen::Matrix<double, 6, 6>& H, Eigen::Matrix<double, 6, 1>& g) const {
    if (!active) return;
    const Eigen::Matrix<double, 6, 1> e = (mean_inv * T).log();
    const Eigen::Matrix<double, 6, 6> J = SE3d::rightJacobianInverse(e);
    H += J.transpose() * info * J;
    g += J.transpose() * info * e;
  }
  /// The prior's part of the score covariance at T: J^T Lambda J.
  Eigen::Matrix<double, 6, 6> scoreCovariance(const SE3d& T) const {
    if (!active) return Eigen::Matrix<double, 6, 6>::Zero();
    const Eigen::Matrix<double, 6, 1> e = (mean_inv * T).log();
    const Eigen::Matrix<double, 6, 6> J = SE3d::rightJacobianInverse(e);
    return J.transpose() * info * J;
  }
};

}  // namespace densevo
