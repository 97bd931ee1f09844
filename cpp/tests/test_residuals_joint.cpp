// The joint photometric + depth term (DVO-SLAM, Kerl et al., IROS 2013): Jacobians of both rows
// against numerical ones, the whitening, the fixed point of the 2x2 scale, the normal equations
// against a direct evaluation, and whole alignments with known motion.
#include "densevo/optim/align.hpp"
#include "densevo/optim/problem.hpp"
#include "densevo/optim/residuals_joint.hpp"

#include "numdiff.hpp"
#include "test_scene.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>

using namespace densevo;
using Vector6d = Eigen::Matrix<double, 6, 1>;

namespace {

using test::FramePair;

LevelContext context(const FramePair& p, int level) { return test::levelContext(p, level, false); }

/// Both rows of point i at T (NaN when invalid), with their Jacobians.
Eigen::Vector2d pairAt(const LevelContext& c, std::size_t i, const SE3d& T, Eigen::Matrix<double, 2, 6>* J) {
  ResidualBuffer b0, b1;
  b0.reserve(c.ref->size());
  b1.reserve(c.ref->size());
  ResidualBuffer* rows[2] = {&b0, &b1};
  const std::size_t n = PhotometricDepthResidual().evaluateRows(c, T.rotationMatrix().cast<float>(),
                                                                T.translation().cast<float>(), i, i + 1, rows, 0);
  if (n != 1) return Eigen::Vector2d::Constant(std::numeric_limits<double>::quiet_NaN());
  if (J)
    for (int k = 0; k < 6; ++k) {
      (*J)(0, k) = b0.j[k][0];
      (*J)(1, k) = b1.j[k][0];
    }
  EXPECT_EQ(b0.point[0], static_cast<std::int32_t>(i));
  EXPECT_EQ(b1.point[0], static_cast<std::int32_t>(i));
  return Eigen::Vector2d(b0.r[0], b1.r[0]);
}

}  // namespace

TEST(JointTerm, JacobiansOfBothRowsMatchNumerical) {
  FramePair p(0.5);
  for (int level : {0, 1}) {
    const LevelContext c = context(p, level);
    ASSERT_GT(c.ref->size(), 1000u);
    std::vector<double> rel[2];
    const double h = 1.0 / p.cam.atLevel(level).fx() * 1.5;  // ~1 px at 1.5 m
    for (std::size_t i = 0; i < c.ref->size() && rel[0].size() < 300; i += c.ref->size() / 400 + 1) {
      Eigen::Matrix<double, 2, 6> Ja;
      if (!pairAt(c, i, p.T_cur_ref, &Ja).allFinite()) continue;
      auto f = [&](const Vector6d& d) { return pairAt(c, i, p.T_cur_ref * SE3d::exp(d), nullptr); };
      const Eigen::MatrixXd Jn = test::numericalJacobian(f, Vector6d::Zero().eval(), h);
      if (!Jn.allFinite()) continue;
      for (int row = 0; row < 2; ++row)
        rel[row].push_back((Ja.row(row) - Jn.row(row)).norm() / std::max(Jn.row(row).norm(), 1e-9));
    }
    ASSERT_GT(rel[0].size(), 200u);
    for (int row = 0; row < 2; ++row) {
      // Median and 80th percentile: points on the creases between walls are legitimately off
      // (as in test_residuals.cpp).
      std::sort(rel[row].begin(), rel[row].end());
      const std::size_t n = rel[row].size();
      EXPECT_LT(rel[row][n / 2], 0.05) << "row " << row << " level " << level;
      EXPECT_LT(rel[row][n * 8 / 10], 0.15) << "row " << row << " level " << level;
    }
  }
}

TEST(JointTerm, SingleRowEvaluateIsTheFirstRow) {
  FramePair p(0.5);
  const LevelContext c = context(p, 1);
  const std::size_t n = c.ref->size();
  ResidualBuffer a, b0, b1;
  a.reserve(n);
  b0.reserve(n);
  b1.reserve(n);
  ResidualBuffer* rows[2] = {&b0, &b1};
  const Eigen::Matrix3f R = p.T_cur_ref.rotationMatrix().cast<float>();
  const Eigen::Vector3f t = p.T_cur_ref.translation().cast<float>();
  const PhotometricDepthResidual term;
  const std::size_t na = term.evaluate(c, R, t, 0, n, a, 0);
  const std::size_t nb = term.evaluateRows(c, R, t, 0, n, rows, 0);
  ASSERT_EQ(na, nb);
  ASSERT_GT(na, n / 2);
  for (std::size_t i = 0; i < na; ++i) {
    ASSERT_EQ(a.r[i], b0.r[i]);
    ASSERT_EQ(a.point[i], b0.point[i]);
  }
}

TEST(JointTerm, WhiteningFactorsTheInverseScale) {
  BivariateScale s;
  s.ii = 4e-4;
  s.iz = -3e-5;
  s.zz = 9e-6;
  ASSERT_TRUE(s.valid());
  const Whitening W = whitening(s);
  Eigen::Matrix2d L;
  L << W.a, 0, W.b, W.c;
  Eigen::Matrix2d S;
  S << s.ii, s.iz, s.iz, s.zz;
  EXPECT_LT(((L * L.transpose()) * S - Eigen::Matrix2d::Identity()).norm(), 1e-5);
  EXPECT_EQ(W.dof, 2.f);
}

TEST(JointTerm, ScaleIterationReachesItsFixedPointAndRecoversACovariance) {
  // Bivariate t samples (nu = 5) with a known scale matrix: r = A g / sqrt(chi2_nu / nu).
  std::mt19937 rng(7);
  std::normal_distribution<double> g(0, 1);
  std::chi_squared_distribution<double> chi(5.0);
  Eigen::Matrix2d S;
  S << 4e-4, 6e-5, 6e-5, 2.5e-5;
  const Eigen::Matrix2d A = S.llt().matrixL();
  const std::size_t n = 200000;
  std::vector<float> rI(n), rZ(n);
  for (std::size_t i = 0; i < n; ++i) {
    const Eigen::Vector2d r = A * Eigen::Vector2d(g(rng), g(rng)) / std::sqrt(chi(rng) / 5.0);
    rI[i] = static_cast<float>(r(0));
    rZ[i] = static_cast<float>(r(1));
  }
  BivariateScaleOptions o;
  o.tolerance = 1e-5f;
  o.max_iterations = 200;
  std::vector<float> scratch;
  const BivariateScale start = bivariateScaleStart(rI.data(), n, rZ.data(), n, o, scratch);
  const BivariateScale s = iterateBivariateScale(n, start, o, [&](const Whitening& W, double* out) {
    bivariateScalePass(rI.data(), rZ.data(), n, W, o.nu, out);
  });
  ASSERT_TRUE(s.valid() && s.depth);
  // Fixed point: Sigma = 1/n sum w r r^T at Sigma.
  double sums[4];
  bivariateScalePass(rI.data(), rZ.data(), n, whitening(s), o.nu, sums);
  EXPECT_NEAR(sums[0] / n / s.ii, 1.0, 1e-4);
  EXPECT_NEAR(sums[2] / n / s.zz, 1.0, 1e-4);
  EXPECT_NEAR(sums[3] / n, 1.0, 1e-4);  // the mean weight at the fixed point (see iterateBivariateScale)
  // The maximum-likelihood scale of t data is their scale matrix (within sampling error).
  EXPECT_NEAR(s.ii / S(0, 0), 1.0, 0.02);
  EXPECT_NEAR(s.zz / S(1, 1), 1.0, 0.02);
  EXPECT_NEAR(s.iz / std::sqrt(s.ii * s.zz), S(0, 1) / std::sqrt(S(0, 0) * S(1, 1)), 0.02);
}

TEST(JointTerm, CollapsedDepthScaleDropsTheDepthRow) {
  std::vector<float> rI = {0.01f, -0.02f, 0.005f, 0.03f, -0.01f}, rZ(5, 0.f);
  BivariateScaleOptions o;
  std::vector<float> scratch;
  const BivariateScale s = bivariateScaleStart(rI.data(), rI.size(), rZ.data(), rZ.size(), o, scratch);
  EXPECT_FALSE(s.depth);
  EXPECT_TRUE(s.valid());
  EXPECT_EQ(whitening(s).dof, 1.f);
}

TEST(JointTerm, NormalEquationsMatchADirectEvaluation) {
  // Few pairs without a depth row, and few with one (the accumulation takes another path then).
  for (int sparse : {0, 1}) {
  SCOPED_TRACE(sparse ? "depth row on every fifth pair" : "depth row on most pairs");
  std::mt19937 rng(3);
  std::normal_distribution<float> g(0, 1);
  const std::size_t n = 2500;  // more than one block of 1024, and a tail
  std::vector<float> rI(n), rZ(n), JI[6], JZ[6];
  for (int k = 0; k < 6; ++k) {
    JI[k].resize(n);
    JZ[k].resize(n);
  }
  for (std::size_t i = 0; i < n; ++i) {
    rI[i] = 0.02f * g(rng);
    rZ[i] = 0.005f * g(rng);
    for (int k = 0; k < 6; ++k) {
      JI[k][i] = g(rng);
      JZ[k][i] = 0.3f * g(rng);
    }
    if (sparse ? i % 5 != 0 : i % 7 == 3) {  // no depth row: NaN and a zero Jacobian (residuals_joint.hpp)
      rZ[i] = std::numeric_limits<float>::quiet_NaN();
      for (int k = 0; k < 6; ++k) JZ[k][i] = 0.f;
    }
  }
  BivariateScale s;
  s.ii = 4e-4;
  s.iz = 2e-5;
  s.zz = 2.5e-5;
  const Whitening W = whitening(s);
  const float* JIp[6] = {JI[0].data(), JI[1].data(), JI[2].data(), JI[3].data(), JI[4].data(), JI[5].data()};
  const float* JZp[6] = {JZ[0].data(), JZ[1].data(), JZ[2].data(), JZ[3].data(), JZ[4].data(), JZ[5].data()};
  NormalEquations ne;
  accumulateBivariate(rI.data(), JIp, rZ.data(), JZp, n, W, 5.f, 2.0, ne);
  ne.symmetrize();
  Eigen::Matrix2d S;
  S << s.ii, s.iz, s.iz, s.zz;
  const Eigen::Matrix2d Si = S.inverse();
  Eigen::Matrix<double, 6, 6> H = Eigen::Matrix<double, 6, 6>::Zero();
  Vector6d b = Vector6d::Zero();
  double cost = 0;
  for (std::size_t i = 0; i < n; ++i) {
    Eigen::Matrix<double, 2, 6> J;
    for (int k = 0; k < 6; ++k) {
      J(0, k) = JI[k][i];
      J(1, k) = JZ[k][i];
    }
    if (std::isnan(rZ[i])) {
      // The marginal of the photometric row: a univariate t with scale ii.
      const double m = double(rI[i]) * rI[i] / s.ii;
      const double w = 2.0 * (5.0 + 1.0) / (5.0 + m);
      H += w * J.row(0).transpose() * J.row(0) / s.ii;
      b += w * J.row(0).transpose() * double(rI[i]) / s.ii;
      cost += 2.0 * 0.5 * 6.0 * std::log1p(m / 5.0);
      continue;
    }
    const Eigen::Vector2d r(rI[i], rZ[i]);
    const double m = r.dot(Si * r);
    const double w = 2.0 * (5.0 + 2.0) / (5.0 + m);  // term weight 2
    H += w * J.transpose() * Si * J;
    b += w * J.transpose() * Si * r;
    cost += 2.0 * 0.5 * 7.0 * std::log1p(m / 5.0);
  }
  EXPECT_LT((ne.H - H).norm(), 1e-4 * H.norm());
  EXPECT_LT((ne.b - b).norm(), 1e-4 * b.norm());
  EXPECT_NEAR(ne.cost / cost, 1.0, 1e-4);
  EXPECT_EQ(ne.count, n);
  // Score weights: J^T (gI, gZ) is the gradient of the pair.
  std::vector<float> gI(n), gZ(n);
  bivariateScoreWeights(rI.data(), rZ.data(), n, W, 5.f, 2.0, gI.data(), gZ.data());
  Vector6d bs = Vector6d::Zero();
  for (std::size_t i = 0; i < n; ++i)
    for (int k = 0; k < 6; ++k) bs(k) += static_cast<double>(gI[i]) * JI[k][i] + static_cast<double>(gZ[i]) * JZ[k][i];
  EXPECT_LT((bs - b).norm(), 1e-4 * b.norm());
  // The scale pass counts the pairs with a depth row only.
  double sums[4];
  bivariateScalePass(rI.data(), rZ.data(), n, W, 5.f, sums);
  double want[4] = {0, 0, 0, 0};
  std::size_t pairs = 0;
  for (std::size_t i = 0; i < n; ++i) {
    if (std::isnan(rZ[i])) continue;
    ++pairs;
    const Eigen::Vector2d r(rI[i], rZ[i]);
    const double w = 7.0 / (5.0 + r.dot(Si * r));
    want[0] += w * r(0) * r(0);
    want[1] += w * r(0) * r(1);
    want[2] += w * r(1) * r(1);
    want[3] += w;
  }
  for (int k = 0; k < 4; ++k) EXPECT_NEAR(sums[k] / want[k], 1.0, 1e-4) << k;
  EXPECT_LT(pairs, n * 9 / 10);  // not vacuous: the missing rows are left out
  }
}

TEST(JointTerm, TheDepthRowFollowsItsStrideAndSlopeLimit) {
  FramePair p(0.5);
  const LevelContext c = context(p, 0);
  const std::size_t n = c.ref->size();
  const Eigen::Matrix3f R = p.T_cur_ref.rotationMatrix().cast<float>();
  const Eigen::Vector3f t = p.T_cur_ref.translation().cast<float>();
  auto rows = [&](const PhotometricDepthResidual& term, ResidualBuffer& b0, ResidualBuffer& b1) {
    b0.reserve(n);
    b1.reserve(n);
    ResidualBuffer* out[2] = {&b0, &b1};
    return term.evaluateRows(c, R, t, 0, n, out, 0);
  };
  ResidualBuffer a0, a1, s0, s1, l0, l1;
  const std::size_t na = rows(PhotometricDepthResidual(), a0, a1);
  const std::size_t ns = rows(PhotometricDepthResidual(3), s0, s1);
  const std::size_t nl = rows(PhotometricDepthResidual(1, 0.5f), l0, l1);
  // The points and the photometric row do not depend on the depth row's rule.
  ASSERT_EQ(na, ns);
  ASSERT_EQ(na, nl);
  std::size_t defined = 0, strided = 0, limited = 0;
  for (std::size_t k = 0; k < na; ++k) {
    ASSERT_EQ(a0.point[k], s0.point[k]);
    ASSERT_EQ(a0.r[k], s0.r[k]);
    ASSERT_EQ(a0.r[k], l0.r[k]);
    const bool has = !std::isnan(a1.r[k]);
    defined += has;
    // Stride 3: the depth row where it is defined and the point's index is a multiple of 3.
    const bool want_s = has && a0.point[k] % 3 == 0;
    ASSERT_EQ(!std::isnan(s1.r[k]), want_s) << k;
    if (want_s) {
      ASSERT_EQ(s1.r[k], a1.r[k]);
    }
    strided += want_s;
    limited += !std::isnan(l1.r[k]);
    if (!std::isnan(l1.r[k])) {
      ASSERT_EQ(l1.r[k], a1.r[k]);
    }
    for (int d = 0; d < 6; ++d) {
      if (!want_s) {
        ASSERT_EQ(s1.j[d][k], 0.f);
      }
      if (std::isnan(l1.r[k])) {
        ASSERT_EQ(l1.j[d][k], 0.f);
      }
    }
  }
  EXPECT_GT(defined, na / 2);
  EXPECT_NEAR(static_cast<double>(strided) / defined, 1.0 / 3.0, 0.05);
  EXPECT_LT(limited, defined);  // the box's edges are steeper than 0.5
  EXPECT_GT(limited, defined / 4);
}

TEST(JointTerm, AlignmentRecoversKnownMotion) {
  const PinholeCamera cam = test::testCamera(320, 240);
  test::BoxScene scene;
  Vector6d xi;
  xi << 0.03, 0.02, -0.03, -2.0 * M_PI / 180, 2.5 * M_PI / 180, 1.0 * M_PI / 180;
  const SE3d T_cur_ref = SE3d::exp(xi);
  auto ref = test::renderFrame(scene, cam, SE3d());
  auto cur = test::renderFrame(scene, cam, T_cur_ref.inverse());
  AlignOptions opt;
  opt.joint_depth = true;
  for (Solver s : {Solver::GaussNewton, Solver::LevenbergMarquardt}) {
    opt.solver = s;
    const AlignResult res = align(*ref, *cur, opt);
    ASSERT_TRUE(res.ok) << toString(res.status);
    const Vector6d e = (T_cur_ref.inverse() * res.T_cur_ref).log();
    EXPECT_LT(1000.0 * e.head<3>().norm(), 1.0) << toString(s);
    EXPECT_LT(e.tail<3>().norm() * 180.0 / M_PI, 0.05) << toString(s);
    EXPECT_TRUE(res.covariance.allFinite());
    EXPECT_GT(res.covariance.trace(), 0.0);
  }
}

TEST(JointTerm, ADuplicatedDepthImageIsIgnoredNotTrusted) {
  Vector6d xi;
  xi << 0.01, -0.005, 0.008, 0.5 * M_PI / 180, -0.8 * M_PI / 180, 0.3 * M_PI / 180;
  const SE3d T_cur_ref = SE3d::exp(xi);
  const test::FramesSharingDepth frames(T_cur_ref);
  AlignOptions opt;
  opt.joint_depth = true;
  const AlignResult res = align(*frames.ref, *frames.cur, opt);
  ASSERT_TRUE(res.ok) << toString(res.status);
  const Vector6d e = (T_cur_ref.inverse() * res.T_cur_ref).log();
  EXPECT_LT(1000.0 * e.head<3>().norm(), 2.0);
  EXPECT_EQ(res.levels.back().depth_residuals, 0u);
}

TEST(JointTerm, OptionsAreValidated) {
  AlignOptions opt;
  opt.joint_depth = true;
  EXPECT_NO_THROW(opt.validate());
  opt.geometric_weight = 0.1;
  EXPECT_THROW(opt.validate(), std::invalid_argument);
  opt.geometric_weight = 0;
  opt.joint_nu = 0;
  EXPECT_THROW(opt.validate(), std::invalid_argument);
  opt.joint_nu = 5;
  opt.joint_depth_stride = 0;
  EXPECT_THROW(opt.validate(), std::invalid_argument);
  opt.joint_depth_stride = 4;
  opt.joint_max_depth_slope = -1;
  EXPECT_THROW(opt.validate(), std::invalid_argument);
  opt.joint_max_depth_slope = std::numeric_limits<float>::infinity();
  EXPECT_THROW(opt.validate(), std::invalid_argument);
  opt.joint_max_depth_slope = 2;
  EXPECT_NO_THROW(opt.validate());
}

TEST(JointTerm, BothRowsEnterTheNormalEquations) {
  // Away from the solution both rows carry information: the depth row has a scale and changes
  // the normal equations of the photometric row alone. (At convergence on this noise-free
  // rendering the depth residuals vanish below 0.1 mm, and the row is dropped.)
  FramePair p(0.5);
  AlignOptions opt;
  opt.joint_depth = true;
  AlignmentProblem joint(*p.ref, *p.cur, opt);
  AlignmentProblem photo(*p.ref, *p.cur, AlignOptions());
  for (AlignmentProblem* m : {&joint, &photo}) {
    m->setLevel(1);
    m->evaluate(SE3d());
  }
  const NormalEquations nj = joint.linearize();
  const NormalEquations np = photo.linearize();
  const TermState& t = joint.terms().front();
  ASSERT_TRUE(t.twoRows());
  EXPECT_GT(t.sigma, 0.f);
  EXPECT_GT(t.sigma2, 1e-4f);
  EXPECT_TRUE(t.joint.depth);
  EXPECT_TRUE(nj.H.allFinite() && nj.b.allFinite());
  EXPECT_GT((nj.H - np.H).norm(), 1e-3 * np.H.norm());
  // The joint term's points are the photometric ones (no depth points are added).
  EXPECT_EQ(joint.points().size(), photo.points().size());
}

TEST(JointTerm, DepthPointsOptionAddsTheDepthTermsPoints) {
  FramePair p(0.5);
  AlignOptions joint;
  joint.joint_depth = true;
  joint.joint_depth_points = true;
  AlignOptions separate;
  separate.geometric_weight = 0.1;
  AlignmentProblem a(*p.ref, *p.cur, joint);
  AlignmentProblem b(*p.ref, *p.cur, separate);
  AlignmentProblem c(*p.ref, *p.cur, AlignOptions());
  for (AlignmentProblem* m : {&a, &b, &c}) m->setLevel(1);
  EXPECT_EQ(a.points().size(), b.points().size());
  EXPECT_GT(a.points().size(), c.points().size());
}
