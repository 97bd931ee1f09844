/// @file align_options.hpp
/// Options, statuses and results of the direct alignment (align.hpp).
#pragma once

#include "densevo/lie/se3.hpp"
#include "densevo/odometry/frame.hpp"
#include "densevo/robust/robust.hpp"

#include <Eigen/Core>

#include <cstddef>
#include <string>
#include <vector>

namespace densevo {

enum class Solver { GaussNewton, LevenbergMarquardt };
const char* toString(Solver s);
/// "gn" / "gauss_newton" or "lm" / "levenberg_marquardt"; throws std::invalid_argument.
Solver parseSolver(const std::string& s);

/// Photometric brightness model (AlignOptions::brightness).
enum class Brightness {
  None,    ///< r = I1 - I2(w(x)): the two images have the same exposure
  Affine,  ///< r = (a I1 + b) - I2(w(x)), gain a and offset b estimated with the motion
  Auto,    ///< Affine on the pairs whose overlap shows an exposure change
           ///< (AlignOptions::brightness_auto_gain, brightness_auto_mean), None on the others
};
const char* toString(Brightness b);
/// "none", "affine" or "auto"; throws std::invalid_argument.
Brightness parseBrightness(const std::string& s);

/// What became of the brightness estimate of an alignment (AlignResult::brightness).
enum class BrightnessStatus {
  Off,             ///< not estimated (brightness = none)
  Estimated,       ///< gain and offset estimated with the motion
  IllConditioned,  ///< the reference intensities cannot separate gain from offset (nearly
                   ///< uniform): dropped, the motion estimated with gain 1, offset 0
  OutOfRange,      ///< a step left the plausible range (AlignOptions::brightness_max_gain, |b| < 1):
                   ///< dropped, the motion estimated with gain 1, offset 0
  Unchanged,       ///< Brightness::Auto: the overlap showed no exposure change, so the model was
                   ///< not used: the motion estimated with gain 1, offset 0, as with None
};
const char* toString(BrightnessStatus s);

/// Outcome of an alignment. Only Converged and MaxIterations are usable estimates.
enum class AlignStatus {
  Converged,        ///< the step or the relative cost decrease fell below its tolerance
  MaxIterations,    ///< the finest level used all its iterations (estimate still usable)
  TooFewResiduals,  ///< too few valid residuals: no depth, no texture, or no overlap
  Degenerate,       ///< the data leave some direction of motion unconstrained
  Diverged,         ///< the estimate ran away from the initial guess beyond the limits
  NonFiniteStep,    ///< the solver produced a non-finite increment
  Inconsistent,     ///< converged, but too few pixels agree: no common view (a jump, another scene)
};
const char* toString(AlignStatus s);

/// The scale estimator's defaults inside the alignment (see AlignOptions::scale).
inline ScaleOptions alignScaleDefaults() {
  ScaleOptions s;
  s.tolerance = 1e-3f;
  return s;
}

/// Every option of the alignment, with defaults that work on TUM RGB-D data at 640x480.
struct AlignOptions {
  // Pyramid.
  int levels = 4;        ///< pyramid levels used; coarsest level = levels - 1
  int finest_level = 0;  ///< 0 = full resolution; 1 = half (the original DVO default)
  int threads = 1;       ///< worker threads for the per-pixel passes (1 = serial)
  // Solver.
  Solver solver = Solver::GaussNewton;
  int max_iterations = 20;                    ///< per level, unless overridden below
  std::vector<int> max_iterations_per_level;  ///< optional, index = level
  double step_tolerance = 1e-5;               ///< stop when ||delta|| (m, rad) is below this
  double cost_tolerance = 1e-4;               ///< stop when the relative cost decrease is below this
  /// Stop a level, without evaluating the step, when the step would move no sampled reference
  /// point by more than this many pixels of that level; the step is still applied. 0 = off.
  double step_pixel_tolerance = 0.1;
  double lm_initial_lambda = 1e-4;            ///< Levenberg-Marquardt: initial damping
  double lm_lambda_up = 4.0;                  ///< factor on rejection
  double lm_lambda_down = 1.0 / 3.0;          ///< factor on acceptance
  double lm_max_lambda = 1e8;                 ///< give up the level beyond this damping
  // Photometric term.
  RobustWeight weight{WeightFunction::StudentT, 5.f};
  /// Scale estimator of the photometric residuals. The IRLS loop re-estimates the scale at every
  /// linearisation, warm-started from the last one, so a relative tolerance of 1e-3 suffices:
  /// a 0.1 % error in sigma changes the weights by less than 0.2 %.
  ScaleOptions scale = alignScaleDefaults();
  // Reference pixel selection (selectReferencePoints in odometry/frame.hpp).
  /// Threshold: |grad I| >= min_gradient / 2^level. Adaptive: per block, relative to the
  /// level's own gradients, with a point budget (the selection_* options).
  SelectionRule selection = SelectionRule::Adaptive;
  float min_gradient = 0.025f;  ///< Threshold: |grad I| per pixel (about 6.4/255) at level 0, halved per level
  /// Adaptive: block side in pixels of level 0; level l uses max(8, selection_block / 2^l)
  /// pixels of its own, i.e. the same image regions down to 8 pixels.
  int selection_block = 16;
  float selection_block_factor = 0.5f;  ///< Adaptive: t_b = factor * block median |grad I| + floor * mean |grad I|
  float selection_floor = 0.25f;        ///< Adaptive: see selection_block_factor (> 0)
  /// Adaptive: the point budget, as a fraction (0, 1] of the pixels of each block at level 0;
  /// level l keeps at most min(1, density 4^l) of its blocks' pixels, i.e. the same number of
  /// points in the same image regions. 1 = no budget.
  float selection_density = 0.15f;
  /// Brightness model of the photometric term: with Affine, a gain a and an offset b of the
  /// current image against the reference one, estimated with the motion in the same
  /// Gauss-Newton/LM iterations (the 2x2 block eliminated by its Schur complement), coarse to
  /// fine from (1, 0). Auto uses it only on the pairs whose exposure changed. Not used by the
  /// joint photometric + depth term (status Off).
  Brightness brightness = Brightness::None;
  /// Plausible range of the gain between the two frames, [1 / max, max] (> 1); a step that leaves
  /// it (or |offset| >= 1) drops the estimate (BrightnessStatus::OutOfRange).
  double brightness_max_gain = 2.0;
  /// Brightness::Auto uses the model on a pair when, at the coarsest level used and the initial
  /// pose, the part of the scene both images see differs in mean intensity by at least
  /// brightness_auto_mean (intensities in [0, 1]) or in standard deviation by a factor of at
  /// least exp(brightness_auto_gain); both >= 0. 0 opens the gate for every pair (Affine); a
  /// large value closes it (None).
  double brightness_auto_gain = 0.03;
  double brightness_auto_mean = 0.02;
  // Geometric term.
  /// Relative weight of the depth residual; 0 = photometric only. The term is dropped for the
  /// rest of an alignment when its residual scale falls below 0.1 mm: both frames then carry
  /// the same depth image, which says nothing about the motion.
  double geometric_weight = 0.0;
  RobustWeight depth_weight{WeightFunction::StudentT, 5.f};
  ScaleOptions depth_scale = alignScaleDefaults();
  /// The combined photometric + depth error of DVO-SLAM (Kerl et al., IROS 2013) instead of the
  /// separate terms: per point the pair (r_I, r_Z) under a bivariate Student-t with joint_nu
  /// degrees of freedom and a 2x2 scale matrix estimated with the motion (residuals_joint.hpp).
  /// Replaces the photometric term (weight, scale estimator and scale tolerance of `scale` are
  /// used for its iteration); geometric_weight must then be 0.
  bool joint_depth = false;
  float joint_nu = 5.f;  ///< degrees of freedom of the bivariate t (> 0)
  /// Factor (0, 1] on the information of the depth row after its scale is estimated: neighbouring
  /// depth residuals of a Kinect are far from independent (structured noise, quantisation, the
  /// colour and depth images taken at different times), so the estimated per-pixel scale
  /// overstates what they know (see docs/accuracy.md).
  double joint_depth_information = 1.0;
  /// The joint term also evaluates the depth term's points (every pixel of even (u, v) with a
  /// defined depth gradient), which carry the geometry of weakly textured surfaces; slower.
  bool joint_depth_points = false;
  /// The joint term's depth row on every k-th reference point only (k >= 1); the others, like the
  /// points whose depth row is undefined or steep, count under the marginal t of their
  /// photometric row (residuals_joint.hpp). With joint_depth_information, k = 1 / information
  /// keeps about the same total depth information at a fraction of its cost.
  int joint_depth_stride = 1;
  /// No depth row where the current depth's gradient exceeds this slope, |dZ/du| f / Z (the
  /// tangent of the surface's angle to the image plane; at a depth edge it is large): there the
  /// linearisation of the depth is not valid. 0: no limit.
  float joint_max_depth_slope = 0.f;
  // Motion prior, a Gaussian on the right increment from the prior mean (the prediction):
  // cost += 1/2 e^T Lambda e, e = log(T_prior^-1 T). Zero = no prior (maximum likelihood).
  Eigen::Matrix<double, 6, 6> prior_information = Eigen::Matrix<double, 6, 6>::Zero();
  // Failure detection.
  int min_residuals = 300;         ///< per level; a level with fewer is skipped, the finest fails
  double min_valid_ratio = 0.05;   ///< finest level: valid residuals / selected points
  /// Photometric consistency of the result: a residual "agrees" when |r| < inlier_threshold
  /// (intensity in [0, 1]); fewer than min_inlier_ratio agreeing residuals -> Inconsistent.
  /// Two views of one scene agree almost everywhere; unrelated images only by chance.
  float inlier_threshold = 0.1f;
  double min_inlier_ratio = 0.6;
  double max_translation = 1.0;    ///< metres from the initial guess before Diverged
  double max_rotation = 1.0;       ///< radians from the initial guess before Diverged
  double degenerate_threshold = 1e-7;  ///< smallest eigenvalue of the normalised H
  // Covariance.
  /// Radius R of the spatial sandwich (HAC) estimate of the covariance: scores of pixels up
  /// to R apart are treated as correlated (Bartlett weights). 0 = the plain inverse of the
  /// normal equations, which assumes independent pixels and is over-confident.
  int covariance_window = 2;

  /// Throws std::invalid_argument naming the option and the expected range.
  void validate() const;
  /// The selection parameters of pyramid level `level`.
  SelectionParams selectionAt(int level, bool depth_points) const;
  int iterationsAt(int level) const {
    return level < static_cast<int>(max_iterations_per_level.size()) ? max_iterations_per_level[level]
                                                                      : max_iterations;
  }
};

/// What happened on one pyramid level.
struct LevelStatistics {
  int level = 0;
  int iterations = 0;
  std::size_t points = 0;     ///< selected reference points
  std::size_t residuals = 0;  ///< valid photometric residuals at the final estimate
  std::size_t depth_residuals = 0;
  double initial_cost = 0, final_cost = 0;
  float sigma = 0, depth_sigma = 0;  ///< estimated residual scales
  bool skipped = false;              ///< too few residuals on this level
  std::vector<double> costs;         ///< cost before each step (frozen scale), then the final one
  std::vector<double> step_norms;    ///< ||delta|| of each step tried
};

struct AlignResult {
  SE3d T_cur_ref;  ///< maps points of the reference camera into the current camera
  /// Covariance of delta in T_true = T_cur_ref * exp(delta) (right perturbation, [v; w]; the
  /// increment acts on reference-camera coordinates).
  Eigen::Matrix<double, 6, 6> covariance = Eigen::Matrix<double, 6, 6>::Zero();
  /// The same uncertainty as a left perturbation, T_true = exp(delta_l) * T_cur_ref (current
  /// camera coordinates): Adj(T) * covariance * Adj(T)^T, as in the lecture.
  Eigen::Matrix<double, 6, 6> covariance_left = Eigen::Matrix<double, 6, 6>::Zero();
  /// Information (inverse covariance before the correlation inflation) of the final level.
  Eigen::Matrix<double, 6, 6> information = Eigen::Matrix<double, 6, 6>::Zero();
  AlignStatus status = AlignStatus::TooFewResiduals;
  bool ok = false;
  int iterations = 0;        ///< all levels
  double cost = 0;           ///< final robust cost (finest level, incl. prior)
  double valid_ratio = 0;    ///< finest level: valid photometric residuals / selected points
  double inlier_ratio = 0;   ///< finest level: share of residuals with |r| < inlier_threshold
  double inflation = 1;      ///< trace(covariance * information) / 6: how much the HAC
                             ///< estimate widens the independent-pixel covariance
  /// The affine brightness at the estimate, I2(w(x)) ~ gain I1(x) + offset (1 and 0 unless
  /// `brightness` is Estimated).
  double gain = 1, offset = 0;
  BrightnessStatus brightness = BrightnessStatus::Off;
  std::vector<LevelStatistics> levels;  ///< coarsest first
};

}  // namespace densevo
