/// @file problem.hpp
/// The data side of one alignment: the registered residual terms, their buffers, residual
/// counts, sums, scales and weights on the current pyramid level, and the passes over them
/// (evaluate, scale estimation, normal equations, cost, covariance scores). The aligner
/// (align.cpp) runs the coarse-to-fine loop over it.
///
/// Every term is one TermState, and every pass is a loop over the terms: a new residual term is
/// one ResidualTerm class plus one entry in registeredTerms (problem.cpp). The first term is the
/// primary one: its residual count decides whether a level is used (min_residuals) and gives
/// the valid and inlier ratios of the result.
#pragma once

#include "densevo/lie/se3.hpp"
#include "densevo/odometry/frame.hpp"
#include "densevo/optim/accumulate.hpp"
#include "densevo/optim/align_options.hpp"
#include "densevo/optim/covariance.hpp"
#include "densevo/optim/normal_equations.hpp"
#include "densevo/optim/residuals.hpp"
#include "densevo/optim/residuals_joint.hpp"
#include "densevo/robust/robust.hpp"

#include <Eigen/Core>

#include <memory>
#include <string>
#include <vector>

namespace densevo {

/// How a residual term takes part in an alignment: the strategy that evaluates it and its
/// robust model. Fixed for the alignment.
struct TermSpec {
  std::shared_ptr<const ResidualTerm> term;
  RobustWeight weight;      ///< weight function of r / sigma
  ScaleOptions scale;       ///< estimator of the term's sigma (re-estimated at every linearisation)
  double term_weight = 1;   ///< factor on the term's normal equations, cost and scores
  /// Residuals fewer than this at a linearisation: the term is left out of it (and out of the
  /// covariance scores) but kept for the next.
  std::size_t min_residuals = 0;
  /// A scale below this means the term carries no information: it is dropped for the rest of
  /// the alignment (0 = never).
  float min_informative_sigma = 0.f;
  /// The term reads the current depth gradient (LevelContext::cur_depth), and the reference
  /// point selection adds the points of the depth term while an active term needs it.
  bool needs_depth = false;
  /// With needs_depth: the selection adds the depth term's points (pixels with a defined depth
  /// gradient). The joint term uses the photometric points only.
  bool adds_depth_points = true;
  /// Two-row term: factor k on the information of row 1 (the depth row). Sigma is estimated as
  /// the maximum-likelihood scale; the cost, weights and normal equations then use
  /// Sigma_k = D^-1 Sigma D^-1, D = diag(1, sqrt(k)) (see AlignOptions::joint_depth_information).
  double row2_information = 1.0;
};

/// The state of one term on the current level: its buffer, per-chunk residual counts and sums,
/// its scale and whether it still takes part.
struct TermState {
  TermSpec spec;
  bool active = true;
  ResidualBuffer* buf = nullptr;     ///< residuals of chunk k at [chunks.begin[k], + count[k])
  std::vector<std::size_t> count;    ///< valid residuals per chunk (last evaluate)
  std::size_t total = 0;             ///< sum of count
  std::vector<double> cost;          ///< robust cost per chunk at the frozen scale (evaluate)
  /// The first pass of the Student-t scale iteration at the frozen scale, per chunk, formed in
  /// evaluate (the next linearisation starts there), and the 1/sigma it was formed with (0:
  /// none).
  std::vector<double> scale_pass;
  float fused_inv = 0.f;
  float sigma = -1.f;                ///< scale of the last linearisation (<= 0: none yet)
  std::size_t reference_count = 0;   ///< residuals at the last linearisation (see dataCost)
  // A two-row term (ResidualTerm::rows() == 2, the bivariate t of residuals_joint.hpp):
  ResidualBuffer* buf2 = nullptr;    ///< row 1 (depth), at the same positions as buf
  BivariateScale joint;              ///< its 2x2 scale (sigma = sqrt(ii), sigma2 = sqrt(zz))
  float sigma2 = -1.f;               ///< scale of row 1 (<= 0: none, or the row was dropped)
  bool twoRows() const { return buf2 != nullptr; }
};

/// The terms of AlignOptions, in order: photometric (always), depth (geometric_weight > 0);
/// with joint_depth, the one joint photometric + depth term instead.
std::vector<TermSpec> registeredTerms(const AlignOptions& options);

class AlignmentProblem {
 public:
  /// Throws std::invalid_argument for invalid options or mismatched frames. `terms` defaults
  /// to registeredTerms(options); at least one.
  AlignmentProblem(const RgbdFrame& reference, const RgbdFrame& current, const AlignOptions& options);
  AlignmentProblem(const RgbdFrame& reference, const RgbdFrame& current, const AlignOptions& options,
                   std::vector<TermSpec> terms);
  ~AlignmentProblem();
  AlignmentProblem(const AlignmentProblem&) = delete;
  AlignmentProblem& operator=(const AlignmentProblem&) = delete;

  const AlignOptions& options() const { return opt_; }
  /// Switches to pyramid level l (reference points, current images, intrinsics).
  void setLevel(int l);
  int level() const { return level_; }
  const LevelContext& context() const { return ctx_; }
  const ReferencePoints& points() const { return *ctx_.ref; }

  /// Pass 1: residuals and Jacobians of every active term at T into the chunks' segments. With
  /// `frozen`, the robust cost and first scale pass of each chunk at the terms' current sigma
  /// (when > 0) are formed in the same pass, while the chunk's residuals are in cache.
  void evaluate(const SE3d& T, bool frozen = false);
  /// Scales of the active terms (warm-started from their sigma) and the normal equations of
  /// the data, from the last evaluate; sets each term's reference_count. While the brightness
  /// is estimated, the 6x6 system returned is the Schur complement of the brightness block,
  /// H - H_pa H_aa^-1 H_pa^T and b - H_pa H_aa^-1 b_a (the pose's marginal information), and
  /// the block is kept for brightnessStep. A block that cannot separate gain from offset drops
  /// the brightness (IllConditioned); the caller then evaluates and linearises again.
  NormalEquations linearize();
  /// Data cost of the last (frozen) evaluate, each term's cost normalised to its
  /// reference_count, so that points leaving the image do not look like a cost decrease.
  double dataCost() const;
  /// Forgets the scales (each level starts afresh: scales differ between levels).
  void resetScales();

  /// Records a step taken after the last evaluate without evaluating it: the covariance
  /// scores use the residuals' linear prediction r + J delta (cleared by evaluate).
  void setPendingStep(const Eigen::Matrix<double, 6, 1>& delta);
  /// Score covariance (covariance.hpp) of the terms that took part in the last linearisation.
  Eigen::Matrix<double, 6, 6> scoreCovariance(int radius);

  /// Largest displacement (pixels of the level) that delta applied at T causes on a sample of
  /// the reference points, to first order.
  double stepPixels(const SE3d& T, const Eigen::Matrix<double, 6, 1>& delta) const;
  // ---- Affine brightness (AlignOptions::brightness) of the primary photometric term ----
  /// Whether the affine model is in use (Affine, a photometric primary term, not dropped): the
  /// residuals are compensated and carry their I1.
  bool brightnessModel() const { return ctx_.brightness; }
  /// Whether linearize estimates the gain and offset (the model, and setBrightnessSolve(true));
  /// otherwise they are held at brightness().
  bool estimatesBrightness() const { return ctx_.brightness && brightness_solve_; }
  void setBrightnessSolve(bool solve);
  /// The (gain, offset) that evaluate uses.
  Eigen::Vector2d brightness() const { return {ctx_.gain, ctx_.offset}; }
  void setBrightness(const Eigen::Vector2d& gain_offset);
  BrightnessStatus brightnessStatus() const { return brightness_status_; }
  /// The brightness increment that goes with the pose increment delta in the system that the
  /// last linearize reduced: dab = -H_aa^-1 (b_a + H_pa^T delta) (zero when not estimated).
  Eigen::Vector2d brightnessStep(const Eigen::Matrix<double, 6, 1>& delta) const;
  /// A starting (gain, offset) that does not depend on the alignment: the means and standard
  /// deviations of I1 and of I2(w(x)) over the primary term's residuals of the last evaluate
  /// matched, gain = std(I2) / std(I1), offset = mean(I2) - gain mean(I1). (A least-squares
  /// estimate from misaligned images shrinks the gain towards 0 by their lack of correlation.)
  /// Returns false, changing nothing, without residuals or contrast; moments that match only
  /// with an implausible gain or offset drop the brightness (OutOfRange) and return false.
  /// With Brightness::Auto, a pair whose exposure did not change (exposureChanged at T, the
  /// pose of the last evaluate) drops the model instead (Unchanged) and returns false.
  bool matchBrightnessMoments(const SE3d& T);
  /// Brightness::Auto's test at the current level and pose T: whether the means of the two
  /// images over the scene both see (each reference pixel with depth against the current pixel
  /// it lands on) differ by brightness_auto_mean, or their standard deviations by a factor
  /// exp(+-brightness_auto_gain). With fewer than 100 such pixels it says changed.
  bool exposureChanged(const SE3d& T) const;
  /// Whether (gain, offset) lies in the plausible range (brightness_max_gain, |offset| < 1).
  bool brightnessPlausible(const Eigen::Vector2d& gain_offset) const;
  /// Stops estimating the brightness for the rest of the alignment, with gain 1, offset 0 from
  /// the next evaluate; `why` becomes the brightness status.
  void dropBrightness(BrightnessStatus why);

  /// Residuals of the primary term in the last evaluate.
  std::size_t primaryCount() const { return terms_.front().total; }
  /// Share of the primary term's residuals with |r| < threshold.
  double inlierRatio(float threshold) const;

  std::vector<TermState>& terms() { return terms_; }
  const std::vector<TermState>& terms() const { return terms_; }
  /// The term whose strategy is called `name`, or nullptr.
  TermState* find(const std::string& name);

 private:
  struct Workspace;
  class Lease;
  float estimateSigma(TermState& t);
  void estimateJointScale(TermState& t);
  bool needsDepth() const;

  const RgbdFrame& ref_;
  const RgbdFrame& cur_;
  AlignOptions opt_;
  std::unique_ptr<Lease> lease_;
  std::vector<TermState> terms_;
  Chunks chunks_;
  std::vector<double> chunk_sum_;          // per-chunk partial sums of scalar passes
  std::vector<NormalEquations> parts_;     // per-chunk partial normal equations
  LevelContext ctx_;
  int level_ = -1;
  float pending_[6] = {0, 0, 0, 0, 0, 0};
  BrightnessStatus brightness_status_ = BrightnessStatus::Off;
  bool brightness_solve_ = true;
  Eigen::Matrix<double, 6, 2> H_pa_ = Eigen::Matrix<double, 6, 2>::Zero();  // brightness block of
  Eigen::Matrix2d H_aa_inv_ = Eigen::Matrix2d::Zero();                      // the last linearize
  Eigen::Vector2d b_a_ = Eigen::Vector2d::Zero();
};

}  // namespace densevo
