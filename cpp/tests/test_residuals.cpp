// Residual terms: analytic Jacobians against numerical ones, and residual values against a
// direct evaluation of the lecture's formula.
#include "densevo/optim/residuals.hpp"

#include "numdiff.hpp"
#include "test_scene.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <string>

using namespace densevo;
using Vector6d = Eigen::Matrix<double, 6, 1>;

namespace {

using test::FramePair;
using test::levelContext;

/// Residual of one point at T (NaN when invalid), in double around a float evaluation.
double residualAt(const ResidualTerm& term, const LevelContext& c, std::size_t i, const SE3d& T, Eigen::Matrix<double, 1, 6>* J) {
  ResidualBuffer buf;
  buf.reserve(c.ref->size());
  const std::size_t n =
      term.evaluate(c, T.rotationMatrix().cast<float>(), T.translation().cast<float>(), i, i + 1, buf, 0);
  if (n != 1) return std::numeric_limits<double>::quiet_NaN();
  if (J)
    for (int k = 0; k < 6; ++k) (*J)(k) = buf.j[k][0];
  return buf.r[0];
}

/// Compares analytic and numerical Jacobians over many points. The numerical derivative
/// uses a step that moves the warped pixel by about one pixel, the scale over which the
/// central-difference image gradient is the slope of the image.
void checkTerm(const ResidualTerm& term, bool depth, double tol) {
  FramePair p(0.5);
  for (int level : {0, 1}) {
    const LevelContext c = levelContext(p, level, depth);
    ASSERT_GT(c.ref->size(), 1000u);
    Eigen::MatrixXd A(0, 6), N(0, 6);
    int used = 0;
    const double h = 1.0 / p.cam.atLevel(level).fx() * 1.5;  // ~1 px at 1.5 m
    for (std::size_t i = 0; i < c.ref->size() && used < 300; i += c.ref->size() / 400 + 1) {
      Eigen::Matrix<double, 1, 6> Ja;
      if (!std::isfinite(residualAt(term, c, i, p.T_cur_ref, &Ja))) continue;
      auto f = [&](const Vector6d& d) {
        Eigen::Matrix<double, 1, 1> r;
        r(0) = residualAt(term, c, i, p.T_cur_ref * SE3d::exp(d), nullptr);
        return r;
      };
      const Eigen::MatrixXd Jn = test::numericalJacobian(f, Vector6d::Zero().eval(), h);
      if (!Jn.allFinite()) continue;
      A.conservativeResize(used + 1, 6);
      N.conservativeResize(used + 1, 6);
      A.row(used) = Ja;
      N.row(used) = Jn.row(0);
      ++used;
    }
    ASSERT_GT(used, 200);
    // Per point: relative error of the whole Jacobian row. Points on the creases between
    // walls (where the depth gradient jumps) are legitimately off, so the test bounds the
    // median and the 80th percentile rather than the worst point.
    std::vector<double> rel(used);
    for (int i = 0; i < used; ++i) rel[i] = (A.row(i) - N.row(i)).norm() / std::max(N.row(i).norm(), 1e-9);
    std::sort(rel.begin(), rel.end());
    EXPECT_LT(rel[used / 2], tol) << term.name() << " level " << level << " median relative error";
    EXPECT_LT(rel[used * 8 / 10], 3 * tol) << term.name() << " level " << level << " 80th percentile";
  }
}

}  // namespace

TEST(Residuals, PhotometricJacobianMatchesNumerical) { checkTerm(PhotometricResidual(), false, 0.05); }

TEST(Residuals, DepthJacobianMatchesNumerical) { checkTerm(DepthResidual(), true, 0.05); }

TEST(Residuals, PhotometricValueIsTheLectureFormula) {
  // r = I1(x) - I2(pi(T Z(x) K^-1 x)), evaluated here independently with the image lookup.
  FramePair p;
  const LevelContext c = levelContext(p, 0, false);
  const ImageView<const float> I2 = p.cur->intensity(0).view();
  int checked = 0;
  for (std::size_t i = 0; i < c.ref->size(); i += 97) {
    const double r = residualAt(PhotometricResidual(), c, i, p.T_cur_ref, nullptr);
    if (!std::isfinite(r)) continue;
    const Eigen::Vector3d P = p.cam.unproject(c.ref->u[i], c.ref->v[i], c.ref->z[i]);
    Eigen::Vector2d uv;
    ASSERT_TRUE(p.cam.project<double>(p.T_cur_ref * P, &uv));
    const double expected = c.ref->intensity[i] - interpolateBilinear(I2, static_cast<float>(uv.x()), static_cast<float>(uv.y()));
    EXPECT_NEAR(r, expected, 1e-5);
    ++checked;
  }
  EXPECT_GT(checked, 100);
}

TEST(Residuals, ZeroAtTheTrueMotionUpToRendering) {
  // Real renders of the same scene: at the true motion the residuals are small (interpolation
  // and supersampling only), at a wrong motion they are not.
  FramePair p;
  const LevelContext c = levelContext(p, 1, true);
  auto rms = [&](const ResidualTerm& term, const SE3d& T) {
    ResidualBuffer buf;
    buf.reserve(c.ref->size());
    const std::size_t n = term.evaluate(c, T.rotationMatrix().cast<float>(), T.translation().cast<float>(), 0,
                                        c.ref->size(), buf, 0);
    double s = 0;
    for (std::size_t i = 0; i < n; ++i) s += double(buf.r[i]) * buf.r[i];
    return std::sqrt(s / std::max<std::size_t>(n, 1));
  };
  Vector6d off;
  off << 0.01, 0, 0, 0, 0.01, 0;
  EXPECT_LT(rms(PhotometricResidual(), p.T_cur_ref), 0.25 * rms(PhotometricResidual(), p.T_cur_ref * SE3d::exp(off)));
  EXPECT_LT(rms(DepthResidual(), p.T_cur_ref), 0.25 * rms(DepthResidual(), p.T_cur_ref * SE3d::exp(off)));
}

TEST(Residuals, InvalidPointsAreDropped) {
  FramePair p;
  LevelContext c = levelContext(p, 1, true);
  // Pointing the camera away: nothing projects into the image.
  Vector6d away;
  away << 0, 0, 0, 0, M_PI, 0;
  ResidualBuffer buf;
  buf.reserve(c.ref->size());
  const SE3d T = SE3d::exp(away);
  EXPECT_EQ(PhotometricResidual().evaluate(c, T.rotationMatrix().cast<float>(), T.translation().cast<float>(), 0,
                                           c.ref->size(), buf, 0),
            0u);
}

// ---- Analytic textures: every Jacobian entry against central differences -------------------

namespace {

/// Current image: a smooth sinusoid of wavelengths 480 and 560 px. Its central-difference
/// gradient is the derivative times sin(w)/w (1 - 3e-5 here) and its bilinear interpolation is
/// within w^2/8 (2e-5) of the gradient in between, so the term's image Jacobian is within
/// about 5e-5 of the exact one.
constexpr double kWu = 2 * M_PI / 480, kWv = 2 * M_PI / 560;
double sinusoid(double u, double v) { return 0.5 + 0.2 * std::sin(kWu * u + 0.4) * std::cos(kWv * v - 0.3); }

/// Depth of a tilted plane: 1 / Z = a + b x + c y, (x, y) = K^-1 (u, v) (a smooth depth map).
double planeDepth(const PinholeCamera& cam, double a, double b, double c, double u, double v) {
  return 1.0 / (a + b * (u - cam.cx()) / cam.fx() + c * (v - cam.cy()) / cam.fy());
}

struct AnalyticPair {
  PinholeCamera cam = test::testCamera(320, 240);
  std::unique_ptr<RgbdFrame> ref, cur;
  SE3d T_cur_ref;
  AnalyticPair() {
    Image<float> I(cam.width(), cam.height()), Zr(cam.width(), cam.height()), Zc(cam.width(), cam.height());
    for (int v = 0; v < cam.height(); ++v)
      for (int u = 0; u < cam.width(); ++u) {
        I(u, v) = static_cast<float>(sinusoid(u, v));
        Zr(u, v) = static_cast<float>(planeDepth(cam, 1 / 1.5, 0.1, -0.08, u, v));
        Zc(u, v) = static_cast<float>(planeDepth(cam, 1 / 1.6, -0.05, 0.12, u, v));
      }
    ref = test::makeFrame(cam, I, Zr);
    cur = test::makeFrame(cam, I, Zc);
    Vector6d xi;
    xi << 0.02, -0.015, 0.03, 0.01, -0.015, 0.012;
    T_cur_ref = SE3d::exp(xi);
  }
};

/// The residual of reference point i at T from the continuous textures, in double: what the
/// term's float evaluation approximates.
double analyticResidual(const AnalyticPair& p, const ReferencePoints& pts, std::size_t i, bool depth, const SE3d& T) {
  const Eigen::Vector3d q = T * Eigen::Vector3d(pts.x[i], pts.y[i], pts.z[i]);
  const double u = p.cam.fx() * q.x() / q.z() + p.cam.cx(), v = p.cam.fy() * q.y() / q.z() + p.cam.cy();
  if (depth) return planeDepth(p.cam, 1 / 1.6, -0.05, 0.12, u, v) - q.z();
  return pts.intensity[i] - sinusoid(u, v);
}

void checkAnalytic(const ResidualTerm& term, bool depth) {
  AnalyticPair p;
  const LevelContext c = levelContext(*p.ref, *p.cur, 0, {0.f, depth}, p.cam);  // every pixel with depth
  ASSERT_GT(c.ref->size(), 10000u);
  int used = 0;
  double worst = 0;
  for (std::size_t i = 0; i < c.ref->size(); i += c.ref->size() / 500 + 1) {
    Eigen::Matrix<double, 1, 6> Ja;
    const double r = residualAt(term, c, i, p.T_cur_ref, &Ja);
    if (!std::isfinite(r)) continue;  // warped outside the image
    // The term evaluates the same function as the continuous model (up to the image
    // interpolation, at most a few 1e-6 here).
    ASSERT_NEAR(r, analyticResidual(p, *c.ref, i, depth, p.T_cur_ref), 2e-5) << term.name() << " point " << i;
    auto f = [&](const Vector6d& d) {
      Eigen::Matrix<double, 1, 1> out;
      out(0) = analyticResidual(p, *c.ref, i, depth, p.T_cur_ref * SE3d::exp(d));
      return out;
    };
    const Eigen::MatrixXd Jn = test::numericalJacobian(f, Vector6d::Zero().eval(), 1e-6);
    const double scale = Jn.cwiseAbs().maxCoeff();
    ASSERT_GT(scale, 0.0);
    for (int k = 0; k < 6; ++k) {
      const double err = std::abs(Ja(k) - Jn(0, k)) / scale;
      worst = std::max(worst, err);
      ASSERT_LT(err, 1e-4) << term.name() << " point " << i << " entry " << k << ": analytic " << Ja(k)
                           << ", numerical " << Jn(0, k);
    }
    ++used;
  }
  EXPECT_GT(used, 300) << term.name();
  ::testing::Test::RecordProperty(std::string(term.name()) + "_worst_relative_entry_error", std::to_string(worst));
}

}  // namespace

TEST(Residuals, PhotometricJacobianOnAnalyticTexturesEntryByEntry) { checkAnalytic(PhotometricResidual(), false); }

TEST(Residuals, DepthJacobianOnAnalyticDepthEntryByEntry) { checkAnalytic(DepthResidual(), true); }
