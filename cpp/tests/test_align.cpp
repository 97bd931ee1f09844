// Whole alignment on ray-cast pairs with known motion, options, status and failure handling.
#include "densevo/optim/align.hpp"

#include "numdiff.hpp"

#include <Eigen/Eigenvalues>
#include "test_scene.hpp"

#include <gtest/gtest.h>

using namespace densevo;
using Vector6d = Eigen::Matrix<double, 6, 1>;
using Matrix6d = Eigen::Matrix<double, 6, 6>;

namespace {

struct Errors {
  double trans_mm, rot_deg;
};

Errors errorOf(const SE3d& est, const SE3d& truth) {
  const Vector6d e = (truth.inverse() * est).log();
  return {1000.0 * e.head<3>().norm(), e.tail<3>().norm() * 180.0 / M_PI};
}

SE3d motion(double tx, double ty, double tz, double rx_deg, double ry_deg, double rz_deg) {
  Vector6d xi;
  xi << tx, ty, tz, rx_deg * M_PI / 180, ry_deg * M_PI / 180, rz_deg * M_PI / 180;
  return SE3d::exp(xi);
}

}  // namespace

class KnownMotion : public ::testing::TestWithParam<std::tuple<const char*, SE3d>> {};

TEST_P(KnownMotion, RecoveredWithoutNoise) {
  const PinholeCamera cam = test::testCamera(320, 240);
  test::BoxScene scene;
  const SE3d T_cur_ref = std::get<1>(GetParam());
  auto ref = test::renderFrame(scene, cam, SE3d());
  auto cur = test::renderFrame(scene, cam, T_cur_ref.inverse());
  AlignOptions opt;
  opt.levels = 4;
  for (Solver s : {Solver::GaussNewton, Solver::LevenbergMarquardt}) {
    opt.solver = s;
    const AlignResult res = align(*ref, *cur, opt);
    ASSERT_TRUE(res.ok) << toString(res.status);
    const Errors e = errorOf(res.T_cur_ref, T_cur_ref);
    EXPECT_LT(e.trans_mm, 1.0) << std::get<0>(GetParam()) << " " << toString(s);
    EXPECT_LT(e.rot_deg, 0.05) << std::get<0>(GetParam()) << " " << toString(s);
  }
}

INSTANTIATE_TEST_SUITE_P(Motions, KnownMotion,
                         ::testing::Values(std::make_tuple("translation", motion(0.04, -0.02, 0.03, 0, 0, 0)),
                                           std::make_tuple("rotation", motion(0, 0, 0, 2.0, -3.0, 1.5)),
                                           std::make_tuple("combined", motion(0.03, 0.02, -0.03, -2.0, 2.5, 1.0))));

namespace {

struct RenderedPair {
  PinholeCamera cam = test::testCamera(320, 240);
  test::BoxScene scene;
  SE3d T_cur_ref = motion(0.02, -0.01, 0.015, 1.0, -1.5, 0.5);
  std::unique_ptr<RgbdFrame> ref, cur;
  void render() {
    ref = test::renderFrame(scene, cam, SE3d());
    cur = test::renderFrame(scene, cam, T_cur_ref.inverse());
  }
};

}  // namespace

TEST(Prior, WeakPriorBarelyMovesATexturedEstimate) {
  RenderedPair p;
  p.render();
  AlignOptions opt;
  const AlignResult ml = align(*p.ref, *p.cur, opt);
  opt.prior_information = Matrix6d::Identity() * 1.0;  // sigma 1 m / 1 rad: weak
  const AlignResult map = align(*p.ref, *p.cur, opt);
  ASSERT_TRUE(ml.ok && map.ok);
  EXPECT_LT(((ml.T_cur_ref.inverse() * map.T_cur_ref).log()).norm(), 1e-4);
}

TEST(Prior, UnobservedMotionFollowsThePrior) {
  // Only the back wall, textured with vertical stripes: translation along y (and rotation
  // about x) leave the image unchanged, so there the estimate must follow the prior mean,
  // while the observed x translation is still recovered.
  RenderedPair p;
  p.scene.planes = {Eigen::Vector4d(0, 0, 1, 3.0)};
  p.T_cur_ref = motion(0.03, 0.0, 0.0, 0, 0, 0);
  {
    Image<float> I0, Z0, I1, Z1;
    // Render with a texture that depends on x only.
    auto render = [&](const SE3d& T_world_cam, Image<float>& I, Image<float>& Z) {
      p.scene.render(p.cam, T_world_cam, I, Z, 3);
      for (int v = 0; v < I.height(); ++v)
        for (int u = 0; u < I.width(); ++u) {
          const Eigen::Vector3d d = T_world_cam.rotationMatrix() *
                                    Eigen::Vector3d((u - p.cam.cx()) / p.cam.fx(), (v - p.cam.cy()) / p.cam.fy(), 1.0);
          Eigen::Vector3d X;
          p.scene.intersect(T_world_cam.translation(), d, &X);
          I(u, v) = static_cast<float>(0.5 + 0.2 * std::sin(9.0 * X.x()) + 0.1 * std::sin(23.0 * X.x() + 1.0));
        }
    };
    render(SE3d(), I0, Z0);
    render(p.T_cur_ref.inverse(), I1, Z1);
    p.ref = test::makeFrame(p.cam, I0, Z0);
    p.cur = test::makeFrame(p.cam, I1, Z1);
  }
  AlignOptions opt;
  const SE3d prior_mean = motion(0.0, 0.02, 0.0, 0, 0, 0);  // says: 2 cm down
  Vector6d info;
  info << 1e4, 1e4, 1e4, 1e4, 1e4, 1e4;  // sigma 1 cm / 0.01 rad
  opt.prior_information = info.asDiagonal();
  const AlignResult res = align(*p.ref, *p.cur, opt, prior_mean, &prior_mean);
  const Eigen::Vector3d t = res.T_cur_ref.translation();
  EXPECT_NEAR(t.x(), 0.03, 2e-3) << "observed direction recovered";
  EXPECT_NEAR(t.y(), 0.02, 2e-3) << "unobserved direction follows the prior";
  // Without the prior the same problem is flagged as degenerate, not reported as good.
  AlignOptions ml;
  const AlignResult bad = align(*p.ref, *p.cur, ml);
  EXPECT_FALSE(bad.ok) << toString(bad.status);
}

TEST(Failures, TexturelessBlackAndMissingDepthAreReportedNotThrown) {
  const PinholeCamera cam = test::testCamera(160, 120);
  Image<float> flat(160, 120, 0.5f), black(160, 120, 0.f), Z(160, 120, 2.f), noZ(160, 120, NAN);
  test::BoxScene scene;
  auto textured = test::renderFrame(scene, cam, SE3d());
  AlignOptions opt;
  const SE3d initial = motion(0.01, 0, 0, 0, 0, 0);
  for (auto* pair : {&flat, &black}) {
    auto a = test::makeFrame(cam, *pair, Z);
    const AlignResult r = align(*a, *a, opt, initial);
    EXPECT_FALSE(r.ok);
    EXPECT_EQ(r.status, AlignStatus::TooFewResiduals);
    EXPECT_TRUE(r.T_cur_ref.matrix().isApprox(initial.matrix())) << "no data: the initial guess, untouched";
    EXPECT_GT(r.covariance.diagonal().minCoeff(), 1.0) << "no data: no confidence";
  }
  Image<float> I, Zs;
  scene.render(cam, SE3d(), I, Zs, 1);
  auto nodepth = test::makeFrame(cam, I, noZ);
  EXPECT_EQ(align(*nodepth, *textured, opt).status, AlignStatus::TooFewResiduals);
  // No overlap: the current camera looks the other way.
  const AlignResult away = align(*textured, *textured, opt, motion(0, 0, 0, 0, 180, 0));
  EXPECT_FALSE(away.ok);
}

TEST(Failures, BadOptionsAndMismatchedFramesThrow) {
  const PinholeCamera cam = test::testCamera(160, 120), big = test::testCamera(320, 240);
  Image<float> I(160, 120, 0.5f), Z(160, 120, 2.f), I2(320, 240, 0.5f), Z2(320, 240, 2.f);
  auto a = test::makeFrame(cam, I, Z);
  auto b = test::makeFrame(big, I2, Z2);
  AlignOptions opt;
  EXPECT_THROW(align(*a, *b, opt), std::invalid_argument);
  opt.levels = 9;
  EXPECT_THROW(align(*a, *a, opt), std::invalid_argument);
  AlignOptions o2;
  o2.finest_level = 4;
  EXPECT_THROW(o2.validate(), std::invalid_argument);
  AlignOptions o3;
  o3.prior_information(0, 1) = 1.0;  // not symmetric
  EXPECT_THROW(o3.validate(), std::invalid_argument);
  AlignOptions o4;
  o4.threads = 0;
  EXPECT_THROW(o4.validate(), std::invalid_argument);
  // No iterations on a coarse level skip it; none on the finest level used would return the
  // initial guess as an estimate.
  AlignOptions o5;
  o5.max_iterations_per_level = {5, 0, 0};
  EXPECT_NO_THROW(o5.validate());
  o5.finest_level = 1;
  EXPECT_THROW(o5.validate(), std::invalid_argument);
  o5.max_iterations_per_level = {0, 3};
  EXPECT_NO_THROW(o5.validate());
  o5.finest_level = 0;
  EXPECT_THROW(o5.validate(), std::invalid_argument);
}

TEST(Solver, LinearizeGradientIsTheCostDerivative) {
  // b of the normal equations is d(cost)/d(delta) at delta = 0 with the scale held fixed.
  // A texture smooth on the scale of pixels, so that the central-difference image gradients
  // of the Jacobian are the slopes the cost sees.
  RenderedPair p;
  p.scene.texture_scale = 0.4;
  p.render();
  AlignOptions opt;
  opt.selection = SelectionRule::Threshold;
  opt.min_gradient = 0.0f;  // every pixel with depth
  Aligner al(*p.ref, *p.cur, opt);
  const SE3d T = p.T_cur_ref * SE3d::exp((Vector6d() << 0.002, -0.001, 0.001, 0.001, 0.002, -0.001).finished());
  float sigma = -1.f;
  const NormalEquations ne = al.linearize(1, T, &sigma);
  ASSERT_GT(ne.count, 1000u);
  ScaleOptions fixed;
  AlignOptions fo = opt;
  fo.scale.type = ScaleEstimator::Fixed;
  fo.scale.fixed_sigma = sigma;
  Aligner al2(*p.ref, *p.cur, fo);
  auto cost = [&](const Vector6d& d) {
    Eigen::Matrix<double, 1, 1> c;
    c(0) = al2.linearize(1, T * SE3d::exp(d)).cost;
    return c;
  };
  const Eigen::MatrixXd g = test::numericalJacobian(cost, Vector6d::Zero().eval(), 2e-3);
  // Points entering/leaving and interpolation make the cost piecewise smooth: 5 % agreement.
  EXPECT_LT((g.transpose() - ne.b).norm(), 0.05 * ne.b.norm()) << g << "\n" << ne.b.transpose();
  // H is symmetric positive definite.
  EXPECT_TRUE(ne.H.isApprox(ne.H.transpose()));
  EXPECT_GT(Eigen::SelfAdjointEigenSolver<Matrix6d>(ne.H).eigenvalues().minCoeff(), 0.0);
}

TEST(Solver, ThreadsGiveBitIdenticalResults) {
  RenderedPair p;
  p.render();
  AlignOptions opt;
  const AlignResult one = align(*p.ref, *p.cur, opt);
  ASSERT_TRUE(one.ok);
  ASSERT_GT(one.levels.back().points, 4096u);  // the finest level runs in parallel
  for (int threads : {2, 3}) {
    opt.threads = threads;
    const AlignResult other = align(*p.ref, *p.cur, opt);
    ASSERT_TRUE(other.ok);
    // The passes sum over a fixed chunking in a fixed order, whatever the thread count.
    EXPECT_EQ(one.T_cur_ref.matrix(), other.T_cur_ref.matrix()) << threads;
    EXPECT_EQ(one.covariance, other.covariance) << threads;
    EXPECT_EQ(one.iterations, other.iterations) << threads;
  }
}

TEST(Solver, InterleavedAlignersOnOneThreadDoNotShareBuffers) {
  RenderedPair p, q;
  q.T_cur_ref = motion(-0.01, 0.02, 0.0, -1.0, 0.5, 2.0);
  p.render();
  q.render();
  const AlignOptions opt;
  const AlignResult ref_p = align(*p.ref, *p.cur, opt);
  const AlignResult ref_q = align(*q.ref, *q.cur, opt);
  Aligner a(*p.ref, *p.cur, opt);
  Aligner b(*q.ref, *q.cur, opt);
  // Linearising one and running the other in between must not disturb either.
  a.linearize(1, SE3d());
  const AlignResult rb = b.run(SE3d());
  const AlignResult ra = a.run(SE3d());
  EXPECT_EQ(ra.T_cur_ref.matrix(), ref_p.T_cur_ref.matrix());
  EXPECT_EQ(rb.T_cur_ref.matrix(), ref_q.T_cur_ref.matrix());
  EXPECT_EQ(ra.covariance, ref_p.covariance);
}

TEST(Solver, StepPixelToleranceSavesIterationsNotAccuracy) {
  RenderedPair p;
  p.render();
  AlignOptions opt;
  opt.step_pixel_tolerance = 0.0;
  const AlignResult full = align(*p.ref, *p.cur, opt);
  opt.step_pixel_tolerance = 0.1;
  const AlignResult early = align(*p.ref, *p.cur, opt);
  ASSERT_TRUE(full.ok && early.ok);
  EXPECT_LT(early.iterations, full.iterations);
  const Errors ef = errorOf(full.T_cur_ref, p.T_cur_ref), ee = errorOf(early.T_cur_ref, p.T_cur_ref);
  EXPECT_LT(ee.trans_mm, 0.2) << ef.trans_mm;
  EXPECT_LT(ee.rot_deg, 0.01) << ef.rot_deg;
}

TEST(Selection, GradientThresholdHalvesPerLevel) {
  RenderedPair p;
  p.render();
  AlignOptions opt;
  opt.selection = SelectionRule::Threshold;
  opt.min_gradient = 0.04f;
  const AlignResult r = align(*p.ref, *p.cur, opt);
  ASSERT_EQ(static_cast<int>(r.levels.size()), opt.levels);
  for (const LevelStatistics& st : r.levels) {
    SelectionParams sel;
    sel.min_gradient = std::ldexp(opt.min_gradient, -st.level);
    EXPECT_EQ(st.points, p.ref->referencePoints(st.level, sel).size()) << st.level;
  }
}

TEST(Selection, AdaptiveLevelsUseTheirOwnBlocksAndBudget) {
  RenderedPair p;
  p.render();
  AlignOptions opt;
  opt.selection = SelectionRule::Adaptive;
  const AlignResult r = align(*p.ref, *p.cur, opt);
  ASSERT_TRUE(r.ok);
  for (const LevelStatistics& st : r.levels) {
    EXPECT_EQ(st.points, p.ref->referencePoints(st.level, opt.selectionAt(st.level, false)).size()) << st.level;
    EXPECT_GT(st.points, 300u) << st.level;
  }
}

TEST(Covariance, LeftIsTheAdjointTransportOfRight) {
  RenderedPair p;
  p.render();
  const AlignResult r = align(*p.ref, *p.cur, AlignOptions());
  ASSERT_TRUE(r.ok);
  const Matrix6d A = r.T_cur_ref.Adj();
  EXPECT_TRUE(r.covariance_left.isApprox(A * r.covariance * A.transpose(), 1e-9));
  // Numerically: a right perturbation delta equals the left perturbation Adj(T) delta.
  const Vector6d d = (Vector6d() << 1e-3, -2e-3, 5e-4, 1e-3, 2e-3, -1e-3).finished();
  const SE3d right = r.T_cur_ref * SE3d::exp(d);
  const Vector6d dl = (right * r.T_cur_ref.inverse()).log();
  EXPECT_LT((dl - A * d).norm(), 1e-6 * d.norm() + 1e-9);
  // Symmetric positive definite.
  EXPECT_TRUE(r.covariance.isApprox(r.covariance.transpose()));
  EXPECT_GT(Eigen::SelfAdjointEigenSolver<Matrix6d>(r.covariance).eigenvalues().minCoeff(), 0.0);
}

TEST(GeometricTerm, ADuplicatedDepthImageIsIgnoredNotTrusted) {
  // One depth image associated with two colour images (TUM lists made by nearest timestamp do
  // this): the depth residuals are all zero at the identity and would pin the estimate there.
  const SE3d T_cur_ref = motion(0.01, -0.005, 0.008, 0.5, -0.8, 0.3);
  const test::FramesSharingDepth frames(T_cur_ref);
  AlignOptions opt;
  const AlignResult photo = align(*frames.ref, *frames.cur, opt);
  opt.geometric_weight = 0.1;
  const AlignResult geo = align(*frames.ref, *frames.cur, opt);
  ASSERT_TRUE(photo.ok && geo.ok) << toString(geo.status);
  EXPECT_LT(errorOf(geo.T_cur_ref, T_cur_ref).trans_mm, 2.0);
  EXPECT_LT(errorOf(geo.T_cur_ref, photo.T_cur_ref).trans_mm, 0.5);
  // The finest level ran photometric residuals only.
  EXPECT_EQ(geo.levels.back().depth_residuals, 0u);
}

// ------------------------------------------------------------------ affine brightness

namespace {

/// The pair of RenderedPair (320x240, 2 cm, 1.9 deg) with the current image made gain I + offset.
struct ExposedPair : RenderedPair {
  std::unique_ptr<RgbdFrame> exposed(double gain, double offset) const {
    Image<float> I, Z;
    scene.render(cam, T_cur_ref.inverse(), I, Z, 3);
    for (int v = 0; v < I.height(); ++v)
      for (int u = 0; u < I.width(); ++u) I(u, v) = static_cast<float>(gain * I(u, v) + offset);
    return test::makeFrame(cam, I, Z);
  }
};

}  // namespace

TEST(Brightness, KnownGainAndOffsetAreRecoveredWithTheMotion) {
  ExposedPair p;
  p.render();
  AlignOptions none, affine;
  none.brightness = Brightness::None;
  affine.brightness = Brightness::Affine;
  const AlignResult base = align(*p.ref, *p.cur, none);
  ASSERT_TRUE(base.ok);
  EXPECT_EQ(base.brightness, BrightnessStatus::Off);
  EXPECT_EQ(base.gain, 1.0);
  EXPECT_EQ(base.offset, 0.0);
  const Errors e0 = errorOf(base.T_cur_ref, p.T_cur_ref);
  for (const auto& go : {std::make_pair(1.3, -0.05), std::make_pair(0.8, 0.1), std::make_pair(1.0, 0.0)}) {
    SCOPED_TRACE("gain " + std::to_string(go.first) + ", offset " + std::to_string(go.second));
    const auto cur = p.exposed(go.first, go.second);
    for (Solver s : {Solver::GaussNewton, Solver::LevenbergMarquardt}) {
      affine.solver = s;
      const AlignResult res = align(*p.ref, *cur, affine);
      ASSERT_TRUE(res.ok) << toString(res.status);
      EXPECT_EQ(res.brightness, BrightnessStatus::Estimated);
      // Within 1 % of the gain, and of the intensity range [0, 1] for the offset.
      EXPECT_NEAR(res.gain, go.first, 0.01 * go.first) << toString(s);
      EXPECT_NEAR(res.offset, go.second, 0.01) << toString(s);
      // The motion as accurately as without the exposure change (and the model).
      const Errors e = errorOf(res.T_cur_ref, p.T_cur_ref);
      EXPECT_LT(e.trans_mm, std::max(1.5 * e0.trans_mm, 0.1)) << toString(s) << " base " << e0.trans_mm;
      EXPECT_LT(e.rot_deg, std::max(1.5 * e0.rot_deg, 0.005)) << toString(s) << " base " << e0.rot_deg;
    }
  }
  // Without the model the exposure change costs accuracy (so the comparison above means something).
  const auto cur = p.exposed(1.3, -0.05);
  const AlignResult plain = align(*p.ref, *cur, none);
  EXPECT_GT(errorOf(plain.T_cur_ref, p.T_cur_ref).trans_mm, 2.0 * errorOf(align(*p.ref, *cur, affine).T_cur_ref,
                                                                          p.T_cur_ref).trans_mm);
}

TEST(Brightness, AnImplausibleGainIsDroppedAndReported) {
  ExposedPair p;
  p.render();
  const auto cur = p.exposed(3.0, 0.0);  // beyond brightness_max_gain = 2
  AlignOptions opt;
  opt.brightness = Brightness::Affine;
  const AlignResult res = align(*p.ref, *cur, opt);
  EXPECT_EQ(res.brightness, BrightnessStatus::OutOfRange);
  EXPECT_EQ(res.gain, 1.0);
  EXPECT_EQ(res.offset, 0.0);
  // A wider plausible range estimates it.
  opt.brightness_max_gain = 4.0;
  const AlignResult wide = align(*p.ref, *cur, opt);
  ASSERT_TRUE(wide.ok) << toString(wide.status);
  EXPECT_EQ(wide.brightness, BrightnessStatus::Estimated);
  EXPECT_NEAR(wide.gain, 3.0, 0.03);
}

namespace {

void expectSameAlignment(const AlignResult& a, const AlignResult& b) {
  EXPECT_EQ(a.status, b.status);
  EXPECT_EQ(a.iterations, b.iterations);
  EXPECT_EQ(a.T_cur_ref.matrix(), b.T_cur_ref.matrix());
  EXPECT_EQ(a.gain, b.gain);
  EXPECT_EQ(a.offset, b.offset);
  EXPECT_EQ(a.cost, b.cost);
}

}  // namespace

TEST(Brightness, AutoUsesTheModelOnlyWhereTheExposureChanged) {
  ExposedPair p;
  p.render();
  AlignOptions none, affine, automatic;
  none.brightness = Brightness::None;
  affine.brightness = Brightness::Affine;
  automatic.brightness = Brightness::Auto;
  {
    SCOPED_TRACE("the same exposure: the alignment without the model, bit for bit");
    const AlignResult res = align(*p.ref, *p.cur, automatic);
    ASSERT_TRUE(res.ok) << toString(res.status);
    EXPECT_EQ(res.brightness, BrightnessStatus::Unchanged);
    expectSameAlignment(res, align(*p.ref, *p.cur, none));
  }
  for (const auto& go : {std::make_pair(1.3, -0.05), std::make_pair(0.95, 0.0), std::make_pair(1.0, 0.04)}) {
    SCOPED_TRACE("gain " + std::to_string(go.first) + ", offset " + std::to_string(go.second) +
                 ": the affine alignment, bit for bit");
    const auto cur = p.exposed(go.first, go.second);
    const AlignResult res = align(*p.ref, *cur, automatic);
    ASSERT_TRUE(res.ok) << toString(res.status);
    EXPECT_EQ(res.brightness, BrightnessStatus::Estimated);
    expectSameAlignment(res, align(*p.ref, *cur, affine));
  }
  // The gates are the options: closed, every pair is aligned without the model; open, with it.
  const auto cur = p.exposed(1.3, -0.05);
  AlignOptions closed = automatic;
  closed.brightness_auto_gain = closed.brightness_auto_mean = 10.0;
  const AlignResult shut = align(*p.ref, *cur, closed);
  EXPECT_EQ(shut.brightness, BrightnessStatus::Unchanged);
  expectSameAlignment(shut, align(*p.ref, *cur, none));
  AlignOptions open = automatic;
  open.brightness_auto_gain = open.brightness_auto_mean = 0.0;
  const AlignResult always = align(*p.ref, *p.cur, open);
  EXPECT_EQ(always.brightness, BrightnessStatus::Estimated);
  expectSameAlignment(always, align(*p.ref, *p.cur, affine));
}

TEST(Brightness, TheJointDepthTermEstimatesItOnItsPhotometricRow) {
  // d e1 / d(gain, offset) = a_i (I1, 1) on the whitened photometric row: the same recovery as
  // the photometric term's, with the depth row on every point and on every fourth.
  ExposedPair p;
  p.render();
  for (int stride : {1, 4}) {
    SCOPED_TRACE("joint_depth_stride " + std::to_string(stride));
    AlignOptions none, affine;
    none.joint_depth = affine.joint_depth = true;
    none.joint_depth_stride = affine.joint_depth_stride = stride;
    affine.brightness = Brightness::Affine;
    const AlignResult base = align(*p.ref, *p.cur, none);
    ASSERT_TRUE(base.ok) << toString(base.status);
    EXPECT_EQ(base.brightness, BrightnessStatus::Off);
    const Errors e0 = errorOf(base.T_cur_ref, p.T_cur_ref);
    for (const auto& go : {std::make_pair(1.3, -0.05), std::make_pair(0.8, 0.1)}) {
      SCOPED_TRACE("gain " + std::to_string(go.first) + ", offset " + std::to_string(go.second));
      const auto cur = p.exposed(go.first, go.second);
      const AlignResult res = align(*p.ref, *cur, affine);
      ASSERT_TRUE(res.ok) << toString(res.status);
      EXPECT_EQ(res.brightness, BrightnessStatus::Estimated);
      EXPECT_NEAR(res.gain, go.first, 0.01 * go.first);
      EXPECT_NEAR(res.offset, go.second, 0.01);
      const Errors e = errorOf(res.T_cur_ref, p.T_cur_ref);
      EXPECT_LT(e.trans_mm, std::max(1.5 * e0.trans_mm, 0.1)) << "base " << e0.trans_mm;
      EXPECT_LT(e.rot_deg, std::max(1.5 * e0.rot_deg, 0.005)) << "base " << e0.rot_deg;
    }
  }
}
