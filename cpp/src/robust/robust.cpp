/// @file robust.cpp
/// Scale estimators, option validation and name parsing of the robust IRLS layer.
#include "densevo/robust/robust.hpp"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <functional>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "densevo/simd/dispatch.hpp"
#include "scale_kernels.hpp"

#define DENSEVO_ROWS_NAMESPACE generic
#include "scale_rows.inc"
#undef DENSEVO_ROWS_NAMESPACE

namespace densevo {
namespace {

/// 1 / Phi^-1(3/4): makes median(|r|) a consistent estimate of sigma for zero-mean Gaussians.
constexpr double kMadToSigma = 1.4826;

/// sqrt(pi / 2): E|r| = sigma * sqrt(2 / pi) for zero-mean Gaussians (fallback start only).
constexpr double kMeanAbsToSigma = 1.2533141373155003;

/// Size of the subsample whose MAD starts the t-scale iteration. The start only needs to be
/// within a factor of a few of the answer, so a fixed-size sample keeps it O(1) in n.
constexpr std::size_t kStartSamples = 1024;


std::string formatValue(double v) {
  std::ostringstream os;
  os << v;
  return os.str();
}

/// Throws unless v is finite and > 0.
void requirePositive(float v, const char* field, const char* meaning) {
  if (!(std::isfinite(v) && v > 0.f)) {
    throw std::invalid_argument(std::string(field) + " (" + meaning + ") must be finite and > 0, got " +
                                formatValue(v));
  }
}

/// Lower-cases and maps '-' to '_', so that "Student-T" and "student_t" parse alike.
std::string normaliseName(const std::string& name) {
  std::string s = name;
  for (char& c : s) {
    c = (c == '-') ? '_' : static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  }
  return s;
}

/// Median of v[0..m), m > 0, by partial sorting (reorders v). For even m it is the mean of the
/// two middle values.
float medianInPlace(std::vector<float>& v, std::size_t m) {
  const std::size_t k = m / 2;
  const auto first = v.begin();
  std::nth_element(first, first + static_cast<std::ptrdiff_t>(k), first + static_cast<std::ptrdiff_t>(m));
  const float upper = v[k];
  if (m % 2 == 1) return upper;
  // After nth_element every element before position k is <= v[k]; the lower middle value is
  // their maximum.
  const float lower = *std::max_element(first, first + static_cast<std::ptrdiff_t>(k));
  return 0.5f * lower + 0.5f * upper;
}

/// One pass of the t-scale fixed point: returns sum_i u_i^2 / (nu + u_i^2), u_i = r_i / sigma.
///
/// Rewriting Kerl et al. 2013, eq. 12, sigma'^2 = 1/n sum_i r_i^2 (nu + 1) / (nu + u_i^2), as
/// sigma'^2 = sigma^2 (nu + 1) / n * sum_i u_i^2 / (nu + u_i^2) bounds every term by 1, so the
/// per-element work can be done in float without overflow; the sum is accumulated in double.
/// The accumulators are kLanes independent lanes (no reordering of a single sum is needed), so
/// the compiler can vectorise the loop without -ffast-math; the lanes are combined at the end.
/// The pass as a dispatched kernel (scale_rows.inc; the generic set is that source compiled
/// for the build's baseline).
const simd::Kernel<kernels::StudentTPassFn> kStudentTPass{&kernels::generic::studentTPass,
                                                          DENSEVO_AVX2_KERNEL(kernels::avx2::studentTPass)};

double studentTPass(const float* r, std::size_t n, float inv_sigma, float nu) {
  return kStudentTPass.get()(r, n, inv_sigma, nu);
}

/// A robust starting scale for the t iteration (see estimateScale); 0 if all residuals are 0.
double studentTStart(const float* r, std::size_t n, std::vector<float>& scratch) {
  const std::size_t stride = (n + kStartSamples - 1) / kStartSamples;  // >= 1 for n >= 1
  const std::size_t m = (n + stride - 1) / stride;
  scratch.resize(m);
  for (std::size_t j = 0; j < m; ++j) scratch[j] = std::abs(r[j * stride]);
  const double mad = kMadToSigma * static_cast<double>(medianInPlace(scratch, m));
  if (mad > 0.0) return mad;
  // More than half of the subsample is exactly zero: fall back to the mean magnitude, which is
  // positive unless every residual is zero.
  double sum_abs = 0.0;
  for (std::size_t i = 0; i < n; ++i) sum_abs += static_cast<double>(std::abs(r[i]));
  return kMeanAbsToSigma * sum_abs / static_cast<double>(n);
}

float estimateStudentTScale(const float* r, std::size_t n, const ScaleOptions& opt,
                            std::vector<float>& scratch, float initial_sigma) {
  const double start = (std::isfinite(initial_sigma) && initial_sigma > 0.f)
                           ? static_cast<double>(initial_sigma)
                           : studentTStart(r, n, scratch);
  return iterateStudentTScale(n, start, opt, [&](float inv_sigma) { return studentTPass(r, n, inv_sigma, opt.nu); });
}

float estimateMadScale(const float* r, std::size_t n, const ScaleOptions& opt,
                       std::vector<float>& scratch) {
  scratch.resize(n);
  for (std::size_t i = 0; i < n; ++i) scratch[i] = std::abs(r[i]);
  const double sigma = kMadToSigma * static_cast<double>(medianInPlace(scratch, n));
  return static_cast<float>(std::max(sigma, static_cast<double>(opt.min_sigma)));
}

}  // namespace

double studentTScalePass(const float* r, std::size_t n, float inv_sigma, float nu) {
  return studentTPass(r, n, inv_sigma, nu);
}

double studentTScaleStart(const float* r, std::size_t n, std::vector<float>& scratch) {
  return n == 0 ? 0.0 : studentTStart(r, n, scratch);
}

float iterateStudentTScale(std::size_t n, double start, const ScaleOptions& opt,
                           const std::function<double(float)>& pass) {
  if (n == 0) return opt.min_sigma;
  const double min_sigma = opt.min_sigma;
  double sigma = start;
  if (!(sigma > 0.0)) return opt.min_sigma;  // all residuals are zero
  sigma = std::max(sigma, min_sigma);
  const double nu = opt.nu;
  const double inv_n = 1.0 / static_cast<double>(n);
  // Aitken's delta-squared extrapolation (Aitken 1926) every second pass: the fixed point
  // converges linearly, by a nearly constant factor per pass (about 3 / (nu + 3)), so the
  // geometric tail sigma_2 - d2^2 / (d2 - d1) of the last three iterates, with d1 = sigma_1 -
  // sigma_0 and d2 = sigma_2 - sigma_1, lands much nearer the fixed point than sigma_2. The
  // stopping rule is the same as without it: a plain pass that changes sigma by at most the
  // tolerance.
  double before = -1.0;  // the iterate before sigma since the last extrapolation, or < 0
  for (int it = 0; it < opt.max_iterations; ++it) {
    const float inv_sigma = static_cast<float>(1.0 / sigma);
    const double mean_g = pass(inv_sigma) * inv_n;
    // Kerl et al. 2013, eq. 12, in the form sigma' = sigma * sqrt((nu + 1) * mean_g).
    const double next = std::max(sigma * std::sqrt((nu + 1.0) * mean_g), min_sigma);
    if (std::abs(next - sigma) <= static_cast<double>(opt.tolerance) * next) {
      sigma = next;
      break;
    }
    if (before > 0.0) {
      const double d1 = sigma - before, d2 = next - sigma;
      // Only for a contracting sequence (|d2| < |d1|), and only to a finite value above the
      // bound: without a positive maximum the iterates fall towards 0 and are left to do so.
      if (std::abs(d2) < std::abs(d1)) {
        const double extrapolated = next - d2 * d2 / (d2 - d1);
        if (std::isfinite(extrapolated) && extrapolated > min_sigma) {
          sigma = extrapolated;
          before = -1.0;
          continue;
        }
      }
    }
    before = sigma;
    sigma = next;
  }
  return static_cast<float>(sigma);
}

void RobustWeight::validate() const {
  const char* meaning = nullptr;
  switch (type) {
    case WeightFunction::L2: return;  // no parameter
    case WeightFunction::Huber: meaning = "Huber threshold k, conventionally 1.345"; break;
    case WeightFunction::Laplace: meaning = "Laplace smoothing eps, conventionally 0.01"; break;
    case WeightFunction::Cauchy: meaning = "Cauchy constant c, conventionally 2.3849"; break;
    case WeightFunction::Tukey: meaning = "Tukey constant c, conventionally 4.6851"; break;
    case WeightFunction::StudentT: meaning = "Student-t degrees of freedom nu, conventionally 5"; break;
  }
  if (meaning == nullptr) {
    throw std::invalid_argument("RobustWeight.type has the invalid value " +
                                std::to_string(static_cast<int>(type)) +
                                "; expected one of l2, huber, laplace, cauchy, tukey, student_t");
  }
  requirePositive(param, "RobustWeight.param", meaning);
}

void ScaleOptions::validate() const {
  switch (type) {
    case ScaleEstimator::Fixed:
      requirePositive(fixed_sigma, "ScaleOptions.fixed_sigma", "the fixed residual scale");
      return;
    case ScaleEstimator::StudentT:
      requirePositive(nu, "ScaleOptions.nu", "Student-t degrees of freedom");
      if (max_iterations < 1) {
        throw std::invalid_argument("ScaleOptions.max_iterations must be >= 1, got " +
                                    std::to_string(max_iterations));
      }
      if (!(std::isfinite(tolerance) && tolerance >= 0.f)) {
        throw std::invalid_argument("ScaleOptions.tolerance must be finite and >= 0, got " +
                                    formatValue(tolerance));
      }
      break;
    case ScaleEstimator::MAD: break;
    default:
      throw std::invalid_argument("ScaleOptions.type has the invalid value " +
                                  std::to_string(static_cast<int>(type)) +
                                  "; expected one of student_t, mad, fixed");
  }
  // StudentT and MAD divide by the result later, so 1 / min_sigma must stay finite in float.
  if (!(std::isfinite(min_sigma) && min_sigma >= std::numeric_limits<float>::min())) {
    throw std::invalid_argument("ScaleOptions.min_sigma must be finite and >= " +
                                formatValue(std::numeric_limits<float>::min()) +
                                " (the smallest normal float), got " + formatValue(min_sigma));
  }
}

float estimateScale(const float* r, std::size_t n, const ScaleOptions& opt,
                    std::vector<float>& scratch, float initial_sigma) {
  opt.validate();
  if (opt.type == ScaleEstimator::Fixed) return opt.fixed_sigma;
  if (n == 0) return opt.min_sigma;
  if (r == nullptr) {
    throw std::invalid_argument("estimateScale: r must not be null when n = " + std::to_string(n) + " > 0");
  }
  if (opt.type == ScaleEstimator::MAD) return estimateMadScale(r, n, opt, scratch);
  return estimateStudentTScale(r, n, opt, scratch, initial_sigma);
}

WeightFunction parseWeightFunction(const std::string& name) {
  const std::string s = normaliseName(name);
  if (s == "l2") return WeightFunction::L2;
  if (s == "huber") return WeightFunction::Huber;
  if (s == "laplace" || s == "l1") return WeightFunction::Laplace;
  if (s == "cauchy") return WeightFunction::Cauchy;
  if (s == "tukey") return WeightFunction::Tukey;
  if (s == "student_t" || s == "t") return WeightFunction::StudentT;
  throw std::invalid_argument("unknown weight function '" + name +
                              "'; expected one of l2, huber, laplace (l1), cauchy, tukey, student_t (t)");
}

const char* toString(WeightFunction t) {
  switch (t) {
    case WeightFunction::L2: return "l2";
    case WeightFunction::Huber: return "huber";
    case WeightFunction::Laplace: return "laplace";
    case WeightFunction::Cauchy: return "cauchy";
    case WeightFunction::Tukey: return "tukey";
    case WeightFunction::StudentT: return "student_t";
  }
  return "unknown";
}

ScaleEstimator parseScaleEstimator(const std::string& name) {
  const std::string s = normaliseName(name);
  if (s == "student_t" || s == "t") return ScaleEstimator::StudentT;
  if (s == "mad") return ScaleEstimator::MAD;
  if (s == "fixed") return ScaleEstimator::Fixed;
  throw std::invalid_argument("unknown scale estimator '" + name +
                              "'; expected one of student_t (t), mad, fixed");
}

const char* toString(ScaleEstimator t) {
  switch (t) {
    case ScaleEstimator::StudentT: return "student_t";
    case ScaleEstimator::MAD: return "mad";
    case ScaleEstimator::Fixed: return "fixed";
  }
  return "unknown";
}

}  // namespace densevo
