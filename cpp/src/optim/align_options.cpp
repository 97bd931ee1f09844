/// @file align_options.cpp
/// Validation and names of the alignment's options and statuses (align_options.hpp).
#include "densevo/optim/align_options.hpp"

#include <Eigen/Eigenvalues>

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace densevo {

const char* toString(Solver s) {
  switch (s) {
    case Solver::GaussNewton: return "gn";
    case Solver::LevenbergMarquardt: return "lm";
  }
  return "?";
}

Solver parseSolver(const std::string& s) {
  if (s == "gn" || s == "gauss_newton" || s == "gauss-newton") return Solver::GaussNewton;
  if (s == "lm" || s == "levenberg_marquardt" || s == "levenberg-marquardt") return Solver::LevenbergMarquardt;
  throw std::invalid_argument("solver: expected 'gn' or 'lm', got '" + s + "'");
}

const char* toString(Brightness b) {
  switch (b) {
    case Brightness::None: return "none";
    case Brightness::Affine: return "affine";
    case Brightness::Auto: return "auto";
  }
  return "?";
}

Brightness parseBrightness(const std::string& s) {
  if (s == "none") return Brightness::None;
  if (s == "affine") return Brightness::Affine;
  if (s == "auto") return Brightness::Auto;
  throw std::invalid_argument("brightness: expected 'none', 'affine' or 'auto', got '" + s + "'");
}

const char* toString(BrightnessStatus s) {
  switch (s) {
    case BrightnessStatus::Off: return "off";
    case BrightnessStatus::Estimated: return "estimated";
    case BrightnessStatus::IllConditioned: return "ill_conditioned";
    case BrightnessStatus::OutOfRange: return "out_of_range";
    case BrightnessStatus::Unchanged: return "unchanged";
  }
  return "?";
}

const char* toString(AlignStatus s) {
  switch (s) {
    case AlignStatus::Converged: return "converged";
    case AlignStatus::MaxIterations: return "max_iterations";
    case AlignStatus::TooFewResiduals: return "too_few_residuals";
    case AlignStatus::Degenerate: return "degenerate";
    case AlignStatus::Diverged: return "diverged";
    case AlignStatus::NonFiniteStep: return "non_finite_step";
    case AlignStatus::Inconsistent: return "inconsistent";
  }
  return "?";
}

namespace {

[[noreturn]] void bad(const std::string& what) { throw std::invalid_argument(what); }

bool finitePositive(double v) { return std::isfinite(v) && v > 0; }

}  // namespace

SelectionParams AlignOptions::selectionAt(int level, bool depth_points) const {
  SelectionParams p;
  // Box-filter downsampling halves the noise of the intensity gradient at every level while
  // edges keep their gradient, so the fixed threshold, set against the noise at full
  // resolution, is halved per level: the same share of noise-only pixels is selected
  // everywhere, and coarse levels keep the weak gradients that widen the basin of convergence.
  p.min_gradient = std::ldexp(min_gradient, -level);
  p.depth_term = depth_points;
  p.rule = selection;
  p.block = std::max(std::min(8, selection_block), selection_block >> std::min(level, 30));
  p.block_factor = selection_block_factor;
  p.floor = selection_floor;
  // The budget is a number of points, the same on every level: selection_density of level 0's
  // pixels (coarse levels, with a quarter of the pixels each, soon keep all that pass).
  p.density = static_cast<float>(std::min(1.0, std::ldexp(static_cast<double>(selection_density), 2 * std::min(level, 30))));
  return p;
}

void AlignOptions::validate() const {
  if (levels < 1 || levels > 12) bad("levels: expected 1..12, got " + std::to_string(levels));
  if (finest_level < 0 || finest_level >= levels)
    bad("finest_level: expected 0..levels-1 (" + std::to_string(levels - 1) + "), got " + std::to_string(finest_level));
  if (threads < 1 || threads > 256) bad("threads: expected 1..256, got " + std::to_string(threads));
  if (max_iterations < 1 || max_iterations > 10000) bad("max_iterations: expected 1..10000, got " + std::to_string(max_iterations));
  for (std::size_t i = 0; i < max_iterations_per_level.size(); ++i)
    if (max_iterations_per_level[i] < 0 || max_iterations_per_level[i] > 10000)
      bad("max_iterations_per_level[" + std::to_string(i) + "]: expected 0..10000, got " +
          std::to_string(max_iterations_per_level[i]));
  // 0 skips the iterations of a coarse level; at the finest level it would return the initial
  // guess as if it were an estimate.
  if (iterationsAt(finest_level) < 1)
    bad("max_iterations_per_level[" + std::to_string(finest_level) +
        "]: the finest level used (finest_level) needs at least 1 iteration, got 0");
  if (!(step_tolerance >= 0) || !std::isfinite(step_tolerance)) bad("step_tolerance: expected a finite value >= 0");
  if (!(cost_tolerance >= 0) || !std::isfinite(cost_tolerance)) bad("cost_tolerance: expected a finite value >= 0");
  if (!(step_pixel_tolerance >= 0) || !std::isfinite(step_pixel_tolerance))
    bad("step_pixel_tolerance: expected a finite value >= 0");
  if (!finitePositive(lm_initial_lambda)) bad("lm_initial_lambda: expected a finite value > 0");
  if (!(lm_lambda_up > 1) || !std::isfinite(lm_lambda_up)) bad("lm_lambda_up: expected a finite value > 1");
  if (!(lm_lambda_down > 0 && lm_lambda_down < 1)) bad("lm_lambda_down: expected a value in (0, 1)");
  if (!(lm_max_lambda > lm_initial_lambda) || !std::isfinite(lm_max_lambda)) bad("lm_max_lambda: expected a finite value > lm_initial_lambda");
  weight.validate();
  depth_weight.validate();
  if (!(min_gradient >= 0) || !std::isfinite(min_gradient)) bad("min_gradient: expected a finite value >= 0");
  if (selection != SelectionRule::Threshold && selection != SelectionRule::Adaptive) bad("selection: unknown rule");
  if (selection_block < 2 || selection_block > 4096)
    bad("selection_block: expected 2..4096, got " + std::to_string(selection_block));
  if (!(selection_block_factor >= 0) || !std::isfinite(selection_block_factor))
    bad("selection_block_factor: expected a finite value >= 0");
  if (!(selection_floor > 0) || !std::isfinite(selection_floor)) bad("selection_floor: expected a finite value > 0");
  if (!(selection_density > 0 && selection_density <= 1)) bad("selection_density: expected a value in (0, 1]");
  if (brightness != Brightness::None && brightness != Brightness::Affine && brightness != Brightness::Auto)
    bad("brightness: expected 'none', 'affine' or 'auto'");
  if (!(brightness_max_gain > 1 && brightness_max_gain <= 100))
    bad("brightness_max_gain: expected a value in (1, 100], got " + std::to_string(brightness_max_gain));
  if (!(brightness_auto_gain >= 0) || !std::isfinite(brightness_auto_gain))
    bad("brightness_auto_gain: expected a finite value >= 0");
  if (!(brightness_auto_mean >= 0) || !std::isfinite(brightness_auto_mean))
    bad("brightness_auto_mean: expected a finite value >= 0");
  if (!(geometric_weight >= 0) || !std::isfinite(geometric_weight)) bad("geometric_weight: expected a finite value >= 0");
  if (!(joint_nu > 0) || !std::isfinite(joint_nu)) bad("joint_nu: expected a finite value > 0");
  if (!(joint_depth_information > 0 && joint_depth_information <= 1))
    bad("joint_depth_information: expected a value in (0, 1]");
  if (joint_depth_stride < 1) bad("joint_depth_stride: expected an integer >= 1");
  if (!(joint_max_depth_slope >= 0) || !std::isfinite(joint_max_depth_slope))
    bad("joint_max_depth_slope: expected a finite value >= 0 (0: no limit)");
  if (joint_depth && geometric_weight != 0)
    bad("geometric_weight: expected 0 with joint_depth (the joint term weighs the depth residual by its "
        "estimated scale)");
  if (!prior_information.allFinite()) bad("prior_information: expected finite values");
  if (!(prior_information - prior_information.transpose()).isZero(1e-9 * (1 + prior_information.norm())))
    bad("prior_information: expected a symmetric matrix");
  if (prior_information.selfadjointView<Eigen::Lower>().eigenvalues().minCoeff() < -1e-9 * (1 + prior_information.norm()))
    bad("prior_information: expected a positive semi-definite matrix");
  if (min_residuals < 6) bad("min_residuals: expected >= 6, got " + std::to_string(min_residuals));
  if (!(min_valid_ratio >= 0 && min_valid_ratio <= 1)) bad("min_valid_ratio: expected a value in [0, 1]");
  if (!(inlier_threshold > 0) || !std::isfinite(inlier_threshold)) bad("inlier_threshold: expected a finite value > 0");
  if (!(min_inlier_ratio >= 0 && min_inlier_ratio <= 1)) bad("min_inlier_ratio: expected a value in [0, 1]");
  if (!finitePositive(max_translation)) bad("max_translation: expected a finite value > 0");
  if (!finitePositive(max_rotation)) bad("max_rotation: expected a finite value > 0");
  if (!(degenerate_threshold >= 0 && degenerate_threshold < 1)) bad("degenerate_threshold: expected a value in [0, 1)");
  if (covariance_window < 0 || covariance_window > 8) bad("covariance_window: expected 0..8, got " + std::to_string(covariance_window));
  auto checkScale = [](const ScaleOptions& s, const char* name) {
    if (!(s.fixed_sigma > 0) || !std::isfinite(s.fixed_sigma)) bad(std::string(name) + ".fixed_sigma: expected a finite value > 0");
    if (!(s.nu > 0) || !std::isfinite(s.nu)) bad(std::string(name) + ".nu: expected a finite value > 0");
    if (s.max_iterations < 1) bad(std::string(name) + ".max_iterations: expected >= 1");
  };
  checkScale(scale, "scale");
  checkScale(depth_scale, "depth_scale");
}

}  // namespace densevo
