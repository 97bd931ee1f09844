/// @file align.cpp
/// The coarse-to-fine estimation of the alignment (Kerl, Sturm, Cremers, ICRA 2013): per level,
/// Gauss-Newton or Levenberg-Marquardt steps on the robust cost of the residual terms plus the
/// motion prior, then one decision on the status of the result and its covariance. The data
/// side (terms, buffers, passes) is AlignmentProblem (problem.hpp).
#include "densevo/optim/align.hpp"

#include "densevo/optim/prior.hpp"
#include "densevo/optim/problem.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace densevo {

using Matrix6d = Eigen::Matrix<double, 6, 6>;
using Vector6d = Eigen::Matrix<double, 6, 1>;

struct Aligner::Impl {
  AlignmentProblem problem;
  Impl(const RgbdFrame& r, const RgbdFrame& c, const AlignOptions& o) : problem(r, c, o) {}

  /// Scale of the term named `name` (<= 0: none, or no such term).
  float sigmaOf(const char* name) {
    const TermState* t = problem.find(name);
    return t ? t->sigma : -1.f;
  }
  /// Residuals of the term named `name` in the last evaluate (0: none, or dropped).
  std::size_t countOf(const char* name) {
    const TermState* t = problem.find(name);
    return t && t->active ? t->total : 0;
  }
  /// linearize at T after an evaluate at T; when that drops the brightness (ill-conditioned),
  /// evaluated and linearised again without it.
  NormalEquations linearizeAt(const SE3d& T) {
    const bool before = problem.estimatesBrightness();
    NormalEquations ne = problem.linearize();
    if (before && !problem.estimatesBrightness()) {
      problem.evaluate(T);
      ne = problem.linearize();
    }
    return ne;
  }
  AlignStatus decideStatus(AlignStatus status, bool have_final, const SE3d& initial, const SE3d& T,
                           const NormalEquations& ne, const MotionPrior& prior, AlignResult& res);
};

Aligner::Aligner(const RgbdFrame& reference, const RgbdFrame& current, const AlignOptions& options)
    : impl_(new Impl(reference, current, options)) {}

Aligner::~Aligner() { delete impl_; }

NormalEquations Aligner::linearize(int level, const SE3d& T, float* sigma, float* depth_sigma) {
  AlignmentProblem& p = impl_->problem;
  if (level < 0 || level >= p.options().levels)
    throw std::invalid_argument("level: expected 0.." + std::to_string(p.options().levels - 1) + ", got " +
                                std::to_string(level));
  p.setLevel(level);
  p.evaluate(T);
  TermState* depth = p.find("depth");
  p.terms().front().sigma = sigma ? *sigma : -1.f;
  if (depth) depth->sigma = depth_sigma ? *depth_sigma : -1.f;
  NormalEquations ne = p.linearize();
  if (sigma) *sigma = p.terms().front().sigma;
  if (depth_sigma && depth) *depth_sigma = depth->sigma;
  return ne;
}

AlignResult Aligner::run(const SE3d& initial, const SE3d* prior_mean) {
  AlignmentProblem& m = impl_->problem;
  const AlignOptions& opt = m.options();
  AlignResult res;
  res.T_cur_ref = initial;
  const MotionPrior prior(prior_mean ? *prior_mean : initial, opt.prior_information);

  SE3d T = initial;
  NormalEquations ne;  // data normal equations at T on the last processed level
  bool have_final = false;
  AlignStatus status = AlignStatus::TooFewResiduals;
  const std::size_t min_res = static_cast<std::size_t>(opt.min_residuals);
  bool brightness_started = false;

  for (int l = opt.levels - 1; l >= opt.finest_level; --l) {
    LevelStatistics st;
    st.level = l;
    m.setLevel(l);
    st.points = m.points().size();
    const bool finest = (l == opt.finest_level);
    m.evaluate(T);
    if (m.primaryCount() < min_res) {
      st.skipped = true;
      st.residuals = m.primaryCount();
      res.levels.push_back(st);
      have_final = false;
      continue;
    }
    m.resetScales();  // each level starts its scale afresh: residual scales differ between levels
    if (m.brightnessModel()) {
      // The coarsest level used starts from the brightness of the image moments and holds it
      // fixed: there the images are misaligned by up to a few pixels, and the least-squares
      // gain of misaligned images shrinks towards 0 by their lack of correlation, which pulls
      // the motion away with it (a minimum of the joint cost that is no alignment). The finer
      // levels, from an estimate within about a pixel, estimate gain and offset with the motion.
      const bool first = !brightness_started;
      brightness_started = true;
      m.setBrightnessSolve(!first || finest);
      if (first && m.matchBrightnessMoments(T)) m.evaluate(T);
    }
    ne = impl_->linearizeAt(T);
    double cost = ne.cost + prior.cost(T);
    st.initial_cost = cost;
    double lambda = opt.lm_initial_lambda;
    status = AlignStatus::MaxIterations;
    const int max_it = opt.iterationsAt(l);
    bool level_done = false;
    int it = 0;
    while (it < max_it && !level_done) {
      ++it;
      Matrix6d H = ne.H;
      Vector6d g = ne.b;
      prior.add(T, H, g);
      if (opt.solver == Solver::LevenbergMarquardt) H.diagonal() *= (1.0 + lambda);
      const Vector6d delta = -H.ldlt().solve(g);
      if (!delta.allFinite()) {
        status = AlignStatus::NonFiniteStep;
        break;
      }
      const SE3d T_new = T * SE3d::exp(delta);
      // The brightness moves with the pose: its back-substituted increment (problem.hpp).
      const Eigen::Vector2d ab = m.brightness();
      const Eigen::Vector2d ab_new = ab + m.brightnessStep(delta);
      st.costs.push_back(cost);
      st.step_norms.push_back(delta.norm());
      if (m.estimatesBrightness() && !m.brightnessPlausible(ab_new)) {
        // Not a plausible exposure change: estimate the motion without the model.
        m.dropBrightness(BrightnessStatus::OutOfRange);
        m.evaluate(T);
        ne = impl_->linearizeAt(T);
        cost = ne.cost + prior.cost(T);
        continue;
      }
      if (opt.step_pixel_tolerance > 0 && m.stepPixels(T, delta) < opt.step_pixel_tolerance) {
        // A sub-pixel-tolerance step changes neither the cost nor the estimate measurably:
        // take it without the evaluation, whose cost is that of a whole iteration. The
        // buffers (statistics, covariance) stay those at the previous estimate.
        T = T_new;
        m.setBrightness(ab_new);
        m.setPendingStep(delta);
        status = AlignStatus::Converged;
        break;
      }
      m.setBrightness(ab_new);
      m.evaluate(T_new, /*frozen=*/true);
      const double cost_new = m.primaryCount() >= min_res ? m.dataCost() + prior.cost(T_new)
                                                          : std::numeric_limits<double>::infinity();
      if (cost_new <= cost) {
        T = T_new;
        const double decrease = cost - cost_new;
        ne = impl_->linearizeAt(T);
        cost = ne.cost + prior.cost(T);
        lambda = std::max(lambda * opt.lm_lambda_down, 1e-12);
        if (delta.norm() < opt.step_tolerance || decrease <= opt.cost_tolerance * std::abs(cost_new)) {
          status = AlignStatus::Converged;
          level_done = true;
        }
      } else {
        // The step did not lower the cost: restore the buffers at T where they are still
        // needed (the next LM step, the covariance of the finest level) and either stop (GN)
        // or damp more (LM).
        m.setBrightness(ab);
        if (opt.solver == Solver::LevenbergMarquardt || finest) m.evaluate(T);
        if (opt.solver == Solver::GaussNewton) {
          status = AlignStatus::Converged;
          level_done = true;
        } else {
          lambda *= opt.lm_lambda_up;
          if (lambda > opt.lm_max_lambda) {
            status = AlignStatus::Converged;
            level_done = true;
          }
        }
      }
    }
    st.iterations = it;
    st.final_cost = cost;
    st.residuals = m.primaryCount();
    st.depth_residuals = impl_->countOf("depth");
    st.sigma = m.terms().front().sigma;
    st.depth_sigma = impl_->sigmaOf("depth");
    if (m.terms().front().twoRows()) {  // the joint term: its depth row
      st.depth_sigma = m.terms().front().sigma2;
      st.depth_residuals = st.depth_sigma > 0 ? st.residuals : 0;
    }
    res.iterations += it;
    res.levels.push_back(st);
    have_final = finest;
    res.cost = cost;
    if (status == AlignStatus::NonFiniteStep) break;
  }
  res.T_cur_ref = T;
  res.brightness = m.brightnessStatus();
  res.gain = m.brightness()(0);
  res.offset = m.brightness()(1);
  res.status = impl_->decideStatus(status, have_final, initial, T, ne, prior, res);
  res.ok = (res.status == AlignStatus::Converged || res.status == AlignStatus::MaxIterations);
  return res;
}

/// The status of the result, and its information and covariance: coverage, photometric
/// consistency, divergence and degeneracy decide the status of a usable estimate; the
/// covariance is the HAC sandwich H^-1 M H^-1 (covariance.hpp), or H^-1 with
/// covariance_window = 0.
AlignStatus Aligner::Impl::decideStatus(AlignStatus status, bool have_final, const SE3d& initial, const SE3d& T,
                                        const NormalEquations& ne, const MotionPrior& prior, AlignResult& res) {
  const AlignOptions& opt = problem.options();
  const std::size_t n = problem.primaryCount();
  const ReferencePoints& pts = problem.points();
  res.valid_ratio = pts.size() ? static_cast<double>(n) / static_cast<double>(pts.size()) : 0.0;
  if (n > 0) res.inlier_ratio = problem.inlierRatio(opt.inlier_threshold);
  auto usable = [&] { return status == AlignStatus::Converged || status == AlignStatus::MaxIterations; };
  if (status != AlignStatus::NonFiniteStep && (!have_final || res.valid_ratio < opt.min_valid_ratio))
    status = AlignStatus::TooFewResiduals;
  if (usable() && have_final && res.inlier_ratio < opt.min_inlier_ratio) status = AlignStatus::Inconsistent;
  // Divergence: how far the estimate moved from the initial guess.
  const Vector6d moved = (initial.inverse() * T).log();
  if (usable() && (moved.head<3>().norm() > opt.max_translation || moved.tail<3>().norm() > opt.max_rotation))
    status = AlignStatus::Diverged;
  // Information and covariance at the final estimate.
  if (have_final) {
    Matrix6d H = ne.H;
    Vector6d g = ne.b;
    // Degeneracy of the data alone, scale-free: eigenvalues of D^-1/2 H D^-1/2.
    const Vector6d d = H.diagonal();
    if (usable()) {
      if (!(d.minCoeff() > 0)) {
        status = AlignStatus::Degenerate;
      } else {
        const Vector6d s = d.cwiseSqrt().cwiseInverse();
        const Matrix6d Hn = s.asDiagonal() * H * s.asDiagonal();
        Eigen::SelfAdjointEigenSolver<Matrix6d> es(Hn, Eigen::EigenvaluesOnly);
        if (es.eigenvalues()(0) < opt.degenerate_threshold) status = AlignStatus::Degenerate;
      }
    }
    Matrix6d M = Matrix6d::Zero();
    const bool hac = opt.covariance_window > 0 && n > 0;
    if (hac) M = problem.scoreCovariance(opt.covariance_window);
    prior.add(T, H, g);
    if (prior.active) M += prior.scoreCovariance(T);
    res.information = H;
    Eigen::LDLT<Matrix6d> ldlt(H);
    const Matrix6d Hinv = ldlt.solve(Matrix6d::Identity());
    if (Hinv.allFinite()) {
      res.covariance = hac ? Matrix6d(Hinv * M * Hinv) : Hinv;
      res.covariance = (0.5 * (res.covariance + res.covariance.transpose())).eval();  // no aliasing
      const Matrix6d A = T.Adj();
      res.covariance_left = A * res.covariance * A.transpose();
      const double tr = (res.covariance * H).trace() / 6.0;
      res.inflation = std::isfinite(tr) ? tr : 1.0;
    } else if (usable()) {
      status = AlignStatus::Degenerate;
    }
  }
  if (!res.covariance.allFinite() || res.covariance.isZero(0.0)) {
    res.covariance = Matrix6d::Identity() * 1e6;  // "nothing known": never a confident zero
    res.covariance_left = res.covariance;
  }
  return status;
}

AlignResult align(const RgbdFrame& reference, const RgbdFrame& current, const AlignOptions& options,
                  const SE3d& initial, const SE3d* prior_mean) {
  Aligner a(reference, current, options);
  return a.run(initial, prior_mean);
}

}  // namespace densevo
