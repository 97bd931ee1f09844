/// @file robust.hpp
/// Robust weighting for iteratively reweighted least squares (IRLS): weight functions and
/// residual-scale estimators.
///
/// Robust weighting has two separate parts (Kerl, Sturm, Cremers, "Robust Odometry Estimation
/// for RGB-D Cameras", ICRA 2013):
///  1. a scale estimator gives the residual scale sigma of the current residuals r_i
///     (estimateScale: Student-t iterative scale, MAD, or a fixed value);
///  2. a weight function w(u) of the normalised residual u = r / sigma gives each residual its
///     IRLS weight (RobustWeight: L2, Huber, Laplace/L1, Cauchy, Tukey, Student-t).
///
/// Every weight function is the IRLS weight w(u) = rho'(u) / u of a loss rho(u) with
/// rho(0) = 0; minimising sum_i rho(r_i / sigma) by Gauss-Newton with the weights held fixed
/// in each iteration gives the normal equations J^T W J dx = -J^T W r.
///
/// The weight functions are the float kernels of namespace kernels, branch-free so that they
/// run per pixel inside the alignment's inner loops, vectorised; the type dispatch is one
/// switch on a loop-invariant value outside the loop (kernels::dispatch).
///
/// References:
///  - P. J. Huber, "Robust Estimation of a Location Parameter", Ann. Math. Statist. 35(1), 1964.
///  - Z. Zhang, "Parameter estimation techniques: a tutorial with application to conic
///    fitting", Image and Vision Computing 15(1), 1997 (Cauchy and Tukey losses and constants).
///  - C. Kerl, J. Sturm, D. Cremers, "Robust Odometry Estimation for RGB-D Cameras", ICRA 2013
///    (Student-t weights and the iterative t-scale).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <stdint.h>
#include <string.h>
#include <functional>
#include <string>
#include <vector>

namespace densevo {

/// Robust loss, i.e. the shape of the IRLS weight w(u) of a normalised residual u = r / sigma.
enum class WeightFunction {
  L2,        ///< least squares, w = 1
  Huber,     ///< quadratic core, linear tails (Huber 1964)
  Laplace,   ///< L1 / Laplace likelihood, smoothed below eps
  Cauchy,    ///< Cauchy (Lorentzian) loss
  Tukey,     ///< Tukey biweight, redescending: w = 0 beyond c
  StudentT,  ///< negative log-likelihood of a Student-t distribution (Kerl et al. 2013)
};

/// How the residual scale sigma is obtained.
enum class ScaleEstimator {
  StudentT,  ///< iterative maximum-likelihood scale of a t-distribution (Kerl et al. 2013, eq. 12)
  MAD,       ///< 1.4826 * median(|r_i|): consistent for Gaussian residuals centred at zero
  Fixed,     ///< a constant supplied by the caller
};

/// Float kernels of the weight functions, w(u) and rho(u) of one type each, written
/// branch-free so that a loop over residuals vectorises: these are the formulas the alignment
/// runs (RobustWeight::weight and rho dispatch to them too, so the tests check this code).
/// rho uses a fast logarithm (logAtLeastOne) because the cost is evaluated for every residual
/// at every iteration.
namespace kernels {
#include "densevo/robust/robust_losses.inc"

}  // namespace kernels

/// A robust weight function with its tuning constant. A value type; cheap to copy.
///
/// `param` is measured in units of the residual scale sigma (the functions take u = r / sigma).
/// Its meaning and the conventional value (defaultParam) depend on `type`:
///  - L2:       unused;
///  - Huber:    threshold k between the quadratic and linear part, 1.345;
///  - Laplace:  smoothing eps below which the weight stops growing, 0.01;
///  - Cauchy:   c = 2.3849;
///  - Tukey:    c = 4.6851;
///  - StudentT: degrees of freedom nu = 5 (the value used by Kerl et al. 2013).
/// The Huber, Cauchy and Tukey constants give 95% asymptotic efficiency at the Gaussian
/// (Huber 1964; Zhang, "Parameter estimation techniques: a tutorial with application to conic
/// fitting", Image and Vision Computing 15(1), 1997).
///
/// The default member values describe the Student-t weight of Kerl et al. When changing
/// `type`, set `param` too (e.g. `RobustWeight::withDefaultParam(WeightFunction::Huber)`):
/// `param` is not adjusted automatically.
struct RobustWeight {
  WeightFunction type = WeightFunction::StudentT;
  float param = 5.f;

  /// The conventional tuning constant of each weight function (see the struct comment);
  /// 0 for L2, whose weight has no parameter. Returns 0 for values outside the enum.
  static float defaultParam(WeightFunction t) {
    switch (t) {
      case WeightFunction::L2: return 0.f;
      case WeightFunction::Huber: return 1.345f;
      case WeightFunction::Laplace: return 0.01f;
      case WeightFunction::Cauchy: return 2.3849f;
      case WeightFunction::Tukey: return 4.6851f;
      case WeightFunction::StudentT: return 5.f;
    }
    return 0.f;
  }

  /// A weight of type `t` with its conventional parameter.
  static RobustWeight withDefaultParam(WeightFunction t) { return RobustWeight{t, defaultParam(t)}; }

  /// IRLS weight w(u) = rho'(u) / u of the normalised residual u = r / sigma, with w(0) the
  /// limit u -> 0 (= rho''(0)). Always finite and >= 0 for finite u and a valid `param`; even
  /// in u and non-increasing in |u|. At u = 0 the values are: 1 (L2, Huber, Cauchy, Tukey),
  /// 1 / eps (Laplace), (nu + 1) / nu (Student-t). The kernel the alignment runs, one value
  /// at a time (loops use kernels::dispatch to hoist the switch).
  /// Precondition: validate() passes (not checked here: this runs per pixel).
  inline float weight(float u) const;

  /// The loss rho(u) whose IRLS weight is weight(u): rho(0) = 0, rho even, rho'(u) = u w(u).
  /// Used for the robust cost of an iterate (accept/reject decisions, reporting).
  ///  - L2:       u^2 / 2.
  ///  - Huber:    u^2 / 2 for |u| <= k, k (|u| - k / 2) otherwise (Huber 1964).
  ///  - Laplace:  u^2 / (2 eps) for |u| <= eps, |u| - eps / 2 otherwise: the L1 loss |u| with a
  ///              quadratic piece below eps, which is what w = 1 / max(|u|, eps) minimises.
  ///  - Cauchy:   c^2 / 2 * log(1 + (u / c)^2) (Zhang 1997).
  ///  - Tukey:    c^2 / 6 * (1 - (1 - (u / c)^2)^3) for |u| <= c, c^2 / 6 otherwise (Zhang 1997).
  ///  - StudentT: (nu + 1) / 2 * log(1 + u^2 / nu): the negative log-likelihood of a
  ///              t-distribution with nu degrees of freedom and unit scale, up to a constant
  ///              (Kerl et al. 2013).
  /// Evaluated in float with the fast logarithm of the kernels: within 3e-6 max(1, rho) of
  /// the exact loss (the fast logarithm's 1e-6 and the rounding of 1 + x in float; tested).
  /// Precondition: validate() passes.
  inline float rho(float u) const;

  /// Checks `type` and `param`. Throws std::invalid_argument naming the field and the expected
  /// range: `param` must be finite and > 0 for every type except L2 (where it is ignored).
  void validate() const;
};

namespace kernels {

/// Calls f(kernel) with the kernel of `w`: one switch outside the loop.
template <class F>
decltype(auto) dispatch(const RobustWeight& w, F&& f) {
  switch (w.type) {
    case WeightFunction::L2: return f(L2{});
    case WeightFunction::Huber: return f(Huber{w.param});
    case WeightFunction::Laplace: return f(Laplace{w.param});
    case WeightFunction::Cauchy: return f(Cauchy{w.param});
    case WeightFunction::Tukey: return f(Tukey{w.param});
    case WeightFunction::StudentT: break;
  }
  return f(StudentT{w.param});
}

}  // namespace kernels

inline float RobustWeight::weight(float u) const {
  return kernels::dispatch(*this, [u](auto k) { return k.weight(u); });
}

inline float RobustWeight::rho(float u) const {
  return kernels::dispatch(*this, [u](auto k) { return k.rho(u); });
}

/// Options of estimateScale. A value type; validate() checks the fields the chosen `type` uses.
struct ScaleOptions {
  ScaleEstimator type = ScaleEstimator::StudentT;
  float nu = 5.f;              ///< StudentT: degrees of freedom of the t-distribution, > 0
  float fixed_sigma = 1.f;     ///< Fixed: the scale returned, > 0
  int max_iterations = 50;     ///< StudentT: cap on fixed-point passes, >= 1
  float tolerance = 1e-5f;     ///< StudentT: stop when |sigma_new - sigma| <= tolerance * sigma_new;
                               ///< >= 0 (0: until sigma is exactly stationary or the cap)
  float min_sigma = 1e-6f;     ///< StudentT, MAD: lower bound of the result, a normal float > 0
                               ///< (keeps 1 / sigma finite)

  /// Throws std::invalid_argument naming the offending field and its expected range.
  void validate() const;
};

/// Estimates the residual scale sigma (a standard-deviation-like scale, not a variance) of the
/// residuals r[0..n).
///
///  - StudentT: the maximum-likelihood scale of a zero-mean t-distribution with `opt.nu`
///    degrees of freedom, by the fixed-point iteration of Kerl et al. 2013, eq. 12:
///        sigma^2 <- 1/n sum_i r_i^2 (nu + 1) / (nu + (r_i / sigma)^2).
///    It starts from `initial_sigma` when that is finite and > 0 (e.g. the previous IRLS
///    iteration's scale), otherwise from a robust start: 1.4826 * median(|r_i|) over an evenly
///    strided subsample of at most 1024 residuals (or, if that is zero, from the mean |r_i|).
///    Each pass is one loop over the n floats with double accumulation; it stops when the
///    relative change of sigma is below `opt.tolerance` or after `opt.max_iterations` passes.
///    The iteration converges linearly: for t-distributed residuals the error shrinks by about
///    3 / (nu + 3) per pass (0.375 for nu = 5), so a start within 5 % needs about 10 plain
///    passes to reach 1e-5. Every second pass of a contracting sequence is therefore followed
///    by Aitken's delta-squared extrapolation of the last three iterates, which takes that to
///    5-6 passes (t-distributed residuals, starts 0.8-1.5 times the answer); the stopping rule
///    stays a plain pass that changes sigma by less than the tolerance. The t-likelihood has
///    no positive maximum when fewer than a fraction 1 / (nu + 1) of the residuals are
///    non-zero; the iteration then decreases towards 0 and the result is `opt.min_sigma`.
///    Robustness: this is an M-estimator of scale with breakdown point 1 / (nu + 1) (1/6 for
///    nu = 5): gross outliers inflate sigma by a bounded factor only while their fraction stays
///    below that, and dominate it beyond.
///  - MAD: 1.4826 * median(|r_i|), the median absolute deviation about zero, not about the
///    sample median: photometric/depth residuals of an alignment are zero-mean by construction
///    at the optimum (a global offset is a model error, not scale), and skipping the median
///    saves a second selection pass. 1.4826 = 1 / Phi^-1(3/4) makes it consistent for
///    Gaussian residuals. For even n the median is the mean of the two middle values.
///  - Fixed: `opt.fixed_sigma`, whatever the residuals.
///
/// Results of StudentT and MAD are clamped below by `opt.min_sigma`, so they are never 0;
/// with n == 0 (no residuals) they return `opt.min_sigma`. Residuals exactly zero are fine.
/// Residuals so large that (r / sigma)^2 overflows count as maximal outliers.
/// `scratch` is working memory reused across calls to avoid allocation (MAD copies |r_i| into
/// it for a partial sort; the StudentT robust start copies the subsample); its contents on
/// entry are ignored and on exit unspecified. `r` is not modified.
/// Preconditions: r[i] not NaN. Throws std::invalid_argument if `opt.validate()` fails or if
/// r is null while n > 0 (StudentT, MAD; Fixed does not read r).
float estimateScale(const float* r, std::size_t n, const ScaleOptions& opt,
                    std::vector<float>& scratch, float initial_sigma = -1.f);

/// Building blocks of the StudentT estimate for residuals that are not one contiguous array
/// (e.g. spread over the chunks of a parallel pass); estimateScale is built from them.
/// studentTScalePass: sum_i u_i^2 / (nu + u_i^2), u_i = r_i * inv_sigma, over r[0..n).
double studentTScalePass(const float* r, std::size_t n, float inv_sigma, float nu);
/// studentTScaleStart: the robust start of estimateScale (MAD of an evenly strided subsample,
/// or the mean |r_i|); 0 when every residual is 0 or n == 0.
double studentTScaleStart(const float* r, std::size_t n, std::vector<float>& scratch);
/// iterateStudentTScale: the fixed-point iteration of estimateScale from `start` over n
/// residuals, where pass(inv_sigma) returns studentTScalePass summed over all of them.
float iterateStudentTScale(std::size_t n, double start, const ScaleOptions& opt,
                           const std::function<double(float)>& pass);

/// Parses a weight-function name: "l2", "huber", "laplace" (or "l1"), "cauchy", "tukey",
/// "student_t" (or "t"). Case-insensitive; '-' is accepted for '_'. Throws
/// std::invalid_argument listing the valid names otherwise.
WeightFunction parseWeightFunction(const std::string& name);

/// Canonical name of a weight function ("l2", "huber", "laplace", "cauchy", "tukey",
/// "student_t"), accepted by parseWeightFunction; "unknown" for values outside the enum.
const char* toString(WeightFunction t);

/// Parses a scale-estimator name: "student_t" (or "t"), "mad", "fixed". Case-insensitive; '-'
/// is accepted for '_'. Throws std::invalid_argument listing the valid names otherwise.
ScaleEstimator parseScaleEstimator(const std::string& name);

/// Canonical name of a scale estimator ("student_t", "mad", "fixed"), accepted by
/// parseScaleEstimator; "unknown" for values outside the enum.
const char* toString(ScaleEstimator t);

}  // namespace densevo
