/// @file normal_equations.hpp
/// Gauss-Newton normal equations of a 6-DoF problem as a value type, accumulated in double
/// and reduced in parallel with +=.
#pragma once

#include <Eigen/Core>

#include <cstddef>

namespace densevo {

/// H = sum_i w_i J_i^T J_i, b = sum_i w_i r_i J_i^T, cost = sum_i rho(r_i), count = #residuals.
/// The increment that minimises the quadratic model is delta = -H^-1 b.
///
/// With the affine brightness (a, b) of the photometric residual estimated too, the Jacobian
/// of a residual w.r.t. (a, b) is K_i = (I1_i, 1), and the system of (delta, da, db) is
///   [ H      H_pa ] [delta]     [ b   ]
///   [ H_pa^T H_aa ] [ dab ] = - [ b_a ],
/// H_pa = sum w J^T K, H_aa = sum w K^T K, b_a = sum w r K^T (zero when not estimated).
struct NormalEquations {
  Eigen::Matrix<double, 6, 6> H = Eigen::Matrix<double, 6, 6>::Zero();
  Eigen::Matrix<double, 6, 1> b = Eigen::Matrix<double, 6, 1>::Zero();
  Eigen::Matrix<double, 6, 2> H_pa = Eigen::Matrix<double, 6, 2>::Zero();
  Eigen::Matrix2d H_aa = Eigen::Matrix2d::Zero();
  Eigen::Vector2d b_a = Eigen::Vector2d::Zero();
  double cost = 0.0;
  std::size_t count = 0;

  NormalEquations& operator+=(const NormalEquations& o) {
    H += o.H;
    b += o.b;
    H_pa += o.H_pa;
    H_aa += o.H_aa;
    b_a += o.b_a;
    cost += o.cost;
    count += o.count;
    return *this;
  }
  /// Adds a block of float partial sums of the brightness rows (accumulate_kernels.hpp,
  /// AccumulateBrightnessLanesFn): H_pa(:, 0), H_aa(0, 0), H_aa(0, 1), b_a(0), then H_pa(:, 1),
  /// H_aa(1, 1), b_a(1).
  void addBrightnessPacked(const float* p) {
    for (int r = 0; r < 6; ++r) H_pa(r, 0) += static_cast<double>(p[r]);
    H_aa(0, 0) += static_cast<double>(p[6]);
    H_aa(0, 1) += static_cast<double>(p[7]);
    b_a(0) += static_cast<double>(p[8]);
    for (int r = 0; r < 6; ++r) H_pa(r, 1) += static_cast<double>(p[9 + r]);
    H_aa(1, 1) += static_cast<double>(p[15]);
    b_a(1) += static_cast<double>(p[16]);
  }
  /// Adds a block of float partial sums: 21 upper-triangle entries of H (row-major), 6 of b.
  void addPacked(const float* packed, double block_cost, std::size_t block_count) {
    int k = 0;
    for (int r = 0; r < 6; ++r)
      for (int c = r; c < 6; ++c) H(r, c) += static_cast<double>(packed[k++]);
    for (int r = 0; r < 6; ++r) b(r) += static_cast<double>(packed[k++]);
    cost += block_cost;
    count += block_count;
  }
  /// Mirrors the upper triangle of H into the lower (accumulation fills only the upper).
  void symmetrize() {
    H.triangularView<Eigen::StrictlyLower>() = H.transpose().triangularView<Eigen::StrictlyLower>();
    H_aa(1, 0) = H_aa(0, 1);
  }
};

}  // namespace densevo
