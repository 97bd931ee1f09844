// The motion prior: its gradient and Gauss-Newton matrix against central differences of its
// cost under the right perturbation T exp(d).
#include "densevo/optim/prior.hpp"

#include "numdiff.hpp"

#include <gtest/gtest.h>

using namespace densevo;
using Vector6d = Eigen::Matrix<double, 6, 1>;
using Matrix6d = Eigen::Matrix<double, 6, 6>;

TEST(MotionPrior, GradientIsTheCostDerivative) {
  Vector6d xm, xt;
  xm << 0.1, -0.05, 0.2, 0.05, 0.1, -0.08;
  xt << 0.13, -0.02, 0.17, 0.09, 0.06, -0.05;
  Matrix6d A = Matrix6d::Random();
  const Matrix6d info = A * A.transpose() + Matrix6d::Identity();
  const MotionPrior prior(SE3d::exp(xm), info);
  ASSERT_TRUE(prior.active);
  const SE3d T = SE3d::exp(xt);
  Matrix6d H = Matrix6d::Zero();
  Vector6d g = Vector6d::Zero();
  prior.add(T, H, g);
  auto cost = [&](const Vector6d& d) {
    Eigen::Matrix<double, 1, 1> c;
    c(0) = prior.cost(T * SE3d::exp(d));
    return c;
  };
  const Eigen::MatrixXd num = test::numericalJacobian(cost, Vector6d::Zero().eval(), 1e-6);
  test::expectJacobianNear(g.transpose(), num, 1e-6, "d_cost_d_delta");
  // H = J^T Lambda J is the Gauss-Newton matrix, and its score part is the same matrix.
  const Vector6d e = (SE3d::exp(xm).inverse() * T).log();
  const Matrix6d J = SE3d::rightJacobianInverse(e);
  EXPECT_LT((H - J.transpose() * info * J).cwiseAbs().maxCoeff(), 1e-12 * H.cwiseAbs().maxCoeff());
  EXPECT_EQ(prior.scoreCovariance(T), H);
  EXPECT_NEAR(prior.cost(T), 0.5 * e.dot(info * e), 1e-15);
}

TEST(MotionPrior, ZeroInformationIsNoPrior) {
  const MotionPrior prior(SE3d(), Matrix6d::Zero());
  EXPECT_FALSE(prior.active);
  Vector6d x;
  x << 1, 2, 3, 0.1, 0.2, 0.3;
  Matrix6d H = Matrix6d::Identity();
  Vector6d g = Vector6d::Ones();
  prior.add(SE3d::exp(x), H, g);
  EXPECT_EQ(H, Matrix6d::Identity());
  EXPECT_EQ(g, Vector6d::Ones());
  EXPECT_EQ(prior.cost(SE3d::exp(x)), 0.0);
  EXPECT_TRUE(prior.scoreCovariance(SE3d::exp(x)).isZero(0.0));
}
