// Tests of densevo/robust/robust.hpp: the float kernels the alignment runs (weights against
// their losses, the losses and the fast logarithm against exact ones), and the
// residual-scale estimators against known distributions and closed-form cases.
#include "densevo/robust/robust.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

namespace densevo {
namespace {

constexpr WeightFunction kAllTypes[] = {WeightFunction::L2,     WeightFunction::Huber,
                                        WeightFunction::Laplace, WeightFunction::Cauchy,
                                        WeightFunction::Tukey,  WeightFunction::StudentT};

/// Every weight function with its default parameter, plus non-default parameters so that a
/// formula that ignored `param` (or used it wrongly) would show up.
std::vector<RobustWeight> weightsUnderTest() {
  std::vector<RobustWeight> ws;
  for (WeightFunction t : kAllTypes) ws.push_back(RobustWeight::withDefaultParam(t));
  ws.push_back({WeightFunction::Huber, 0.5f});
  ws.push_back({WeightFunction::Huber, 3.f});
  ws.push_back({WeightFunction::Laplace, 1e-3f});
  ws.push_back({WeightFunction::Laplace, 0.5f});
  ws.push_back({WeightFunction::Cauchy, 0.7f});
  ws.push_back({WeightFunction::Tukey, 2.f});
  ws.push_back({WeightFunction::StudentT, 1.f});
  ws.push_back({WeightFunction::StudentT, 2.5f});
  ws.push_back({WeightFunction::StudentT, 40.f});
  return ws;
}

std::string describe(const RobustWeight& w) {
  return std::string(toString(w.type)) + " param=" + std::to_string(w.param);
}

/// True if rho is not twice differentiable within `margin` of u (Huber, Laplace and Tukey
/// switch formulas at |u| = param), where central differences lose their O(h^2) accuracy.
bool nearKink(const RobustWeight& w, double u, double margin) {
  const bool has_kink = w.type == WeightFunction::Huber || w.type == WeightFunction::Laplace ||
                        w.type == WeightFunction::Tukey;
  return has_kink && std::abs(std::abs(u) - static_cast<double>(w.param)) < margin;
}

/// Normalised residuals at which weights are compared with rho: a uniform grid over [-15, 15]
/// (offset so that it misses 0) and log-spaced magnitudes from 1e-4 to 1e3 of both signs.
std::vector<double> sampleResiduals() {
  std::vector<double> us;
  for (double u = -15.0 + 0.00731; u < 15.0; u += 0.0137) us.push_back(u);
  for (double e = -4.0; e <= 3.0; e += 0.05) {
    us.push_back(std::pow(10.0, e));
    us.push_back(-std::pow(10.0, e));
  }
  return us;
}

TEST(RobustWeight, DefaultParamsAreTheConventionalConstants) {
  EXPECT_EQ(RobustWeight::defaultParam(WeightFunction::Huber), 1.345f);
  EXPECT_EQ(RobustWeight::defaultParam(WeightFunction::Cauchy), 2.3849f);
  EXPECT_EQ(RobustWeight::defaultParam(WeightFunction::Tukey), 4.6851f);
  EXPECT_EQ(RobustWeight::defaultParam(WeightFunction::StudentT), 5.f);
  EXPECT_GT(RobustWeight::defaultParam(WeightFunction::Laplace), 0.f);
  // The default-constructed weight is the Student-t weight of Kerl et al. with its nu.
  const RobustWeight w;
  EXPECT_EQ(w.type, WeightFunction::StudentT);
  EXPECT_EQ(w.param, RobustWeight::defaultParam(WeightFunction::StudentT));
  for (WeightFunction t : kAllTypes) {
    const RobustWeight d = RobustWeight::withDefaultParam(t);
    EXPECT_EQ(d.type, t);
    EXPECT_EQ(d.param, RobustWeight::defaultParam(t));
    EXPECT_NO_THROW(d.validate()) << toString(t);
  }
}

/// The losses in double with the exact logarithm, written from the formulas of robust.hpp
/// independently of the float kernels: the reference the kernels are checked against.
double exactRho(const RobustWeight& w, double u) {
  const double p = w.param;
  const double a = std::abs(u);
  switch (w.type) {
    case WeightFunction::L2: return 0.5 * u * u;
    case WeightFunction::Huber: return a <= p ? 0.5 * u * u : p * (a - 0.5 * p);
    case WeightFunction::Laplace: return a <= p ? 0.5 * u * u / p : a - 0.5 * p;
    case WeightFunction::Cauchy: return 0.5 * p * p * std::log1p((u / p) * (u / p));
    case WeightFunction::Tukey: {
      const double s = 1.0 - std::min((u / p) * (u / p), 1.0);
      return p * p / 6.0 * (1.0 - s * s * s);
    }
    case WeightFunction::StudentT: return 0.5 * (p + 1.0) * std::log1p(u * u / p);
  }
  return 0.0;
}

// The defining property of an IRLS weight: w(u) = rho'(u) / u, with rho' from central
// differences of the exact loss in double.
TEST(RobustWeight, WeightEqualsRhoDerivativeOverU) {
  const double h = 1e-6;
  for (const RobustWeight& w : weightsUnderTest()) {
    SCOPED_TRACE(describe(w));
    int checked = 0;
    for (double u_sample : sampleResiduals()) {
      // Compare at the float the weight actually sees.
      const float uf = static_cast<float>(u_sample);
      const double u = uf;
      if (nearKink(w, u, 1e3 * h)) continue;
      const double drho = (exactRho(w, u + h) - exactRho(w, u - h)) / (2.0 * h);
      const double expected = drho / u;
      const double got = w.weight(uf);
      ASSERT_NEAR(got, expected, 2e-6 * std::max(1.0, std::abs(expected))) << "u = " << u;
      ++checked;
    }
    EXPECT_GT(checked, 2000);
  }
}

// The same property on the float loss the solver sums (fast logarithm included): central
// differences of rho in float with a step of 1 % of |u|, at least 0.02, so that the rounding
// of rho (of 1 + x in float, for the log-based losses) stays far below the step's effect.
// Kinks and |u| < 0.05 are left out.
TEST(RobustWeight, FloatRhoDerivativeOverUIsTheWeight) {
  for (const RobustWeight& w : weightsUnderTest()) {
    SCOPED_TRACE(describe(w));
    int checked = 0;
    for (double u_sample : sampleResiduals()) {
      const float u = static_cast<float>(u_sample);
      if (std::abs(u) < 0.05f || std::abs(u) > 100.f) continue;
      const float h = std::max(0.01f * std::abs(u), 0.02f);
      if (nearKink(w, u, 2.0 * h)) continue;
      const double drho = (static_cast<double>(w.rho(u + h)) - static_cast<double>(w.rho(u - h))) /
                          (static_cast<double>(u + h) - static_cast<double>(u - h));
      const double expected = static_cast<double>(w.weight(u)) * u;
      // Truncation, h^2 / 6 times the third derivative: below 1e-4 of rho' for the smooth
      // losses; Tukey's |rho'''| reaches 8 / c at the kink, where rho' itself goes to 0.
      const double trunc = w.type == WeightFunction::Tukey ? 2.0 * h * h / 6.0 * 8.0 / w.param : 0.0;
      ASSERT_NEAR(drho, expected, 2e-3 * std::max(0.05, std::abs(expected)) + trunc) << "u = " << u;
      ++checked;
    }
    EXPECT_GT(checked, 1500);
  }
}

// The float loss against the exact one over the whole range the solver sees: the fast
// logarithm (1e-6 relative) and the rounding of 1 + x in float (6e-8 absolute in x) give at
// most 3e-6 max(1, rho).
TEST(RobustWeight, FloatRhoMatchesTheExactLoss) {
  for (const RobustWeight& w : weightsUnderTest()) {
    SCOPED_TRACE(describe(w));
    for (double u_sample : sampleResiduals()) {
      const float u = static_cast<float>(u_sample);
      const double exact = exactRho(w, u);
      ASSERT_NEAR(w.rho(u), exact, 3e-6 * std::max(1.0, exact)) << "u = " << u;
    }
  }
}

// The fast logarithm of the kernels: relative error below 1e-6 over [1, FLT_MAX], checked on
// every 61st float of the range (every exponent, mantissas throughout), on both sides of the
// sqrt(2) switch, and at the ends.
TEST(FastLogarithm, RelativeErrorBelowOneInAMillionOverItsRange) {
  std::uint32_t lo_bits, hi_bits;
  const float one = 1.f, top = std::numeric_limits<float>::max();
  std::memcpy(&lo_bits, &one, sizeof(one));
  std::memcpy(&hi_bits, &top, sizeof(top));
  double worst = 0;
  float worst_at = 1.f;
  std::size_t checked = 0;
  auto check = [&](float y) {
    const double exact = std::log(static_cast<double>(y));
    const double got = kernels::logAtLeastOne(y);
    if (y == 1.f) {
      EXPECT_EQ(got, 0.0);
      return;
    }
    const double rel = std::abs(got - exact) / exact;
    if (rel > worst) {
      worst = rel;
      worst_at = y;
    }
    ++checked;
  };
  for (std::uint32_t b = lo_bits; b <= hi_bits && b >= lo_bits; b += 61) {
    float y;
    std::memcpy(&y, &b, sizeof(y));
    check(y);
  }
  for (float y : {1.f, std::nextafter(1.f, 2.f), std::sqrt(2.f), std::nextafter(std::sqrt(2.f), 0.f),
                  std::nextafter(std::sqrt(2.f), 2.f), 2.f, std::nextafter(2.f, 0.f), top})
    check(y);
  EXPECT_GT(checked, std::size_t{10'000'000});
  EXPECT_LT(worst, 1e-6) << "worst at y = " << worst_at;
}

// w(0) is not rho'(0)/0 but its limit rho''(0); checked by a second central difference of the
// exact loss, by the curvature of the float loss near 0, by continuity of w at 0, and against
// the closed-form limits.
TEST(RobustWeight, WeightAtZeroIsTheLimit) {
  for (const RobustWeight& w : weightsUnderTest()) {
    SCOPED_TRACE(describe(w));
    EXPECT_EQ(w.rho(0.f), 0.f);
    const double h = 1e-5;  // below every kink parameter used here (Laplace eps >= 1e-3)
    const double rho2 = (exactRho(w, h) - 2.0 * exactRho(w, 0.0) + exactRho(w, -h)) / (h * h);
    const float w0 = w.weight(0.f);
    EXPECT_NEAR(w0, rho2, 1e-5 * std::max(1.0, rho2));
    // rho(u) = w(0) u^2 / 2 + O(u^4) below the kinks; u = 0.03 keeps 1 + u^2 / nu resolvable
    // in float (relative rounding below 1e-4).
    const float u = 0.03f * std::min(1.f, w.type == WeightFunction::L2 ? 1.f : w.param);
    EXPECT_NEAR(w.rho(u) / (0.5 * u * u), w0, 2e-3 * std::max(1.f, w0));
    EXPECT_NEAR(w0, w.weight(1e-7f), 1e-5f * std::max(1.f, w0));
    EXPECT_NEAR(w0, w.weight(-1e-7f), 1e-5f * std::max(1.f, w0));
    float limit = 1.f;
    if (w.type == WeightFunction::Laplace) limit = 1.f / w.param;
    if (w.type == WeightFunction::StudentT) limit = (w.param + 1.f) / w.param;
    EXPECT_FLOAT_EQ(w0, limit);
  }
}

// rho is continuous where its formula switches (the derivative test only sees rho' and would
// miss a jump), and is continuously differentiable there: the one-sided slopes agree.
TEST(RobustWeight, RhoIsContinuousAtKinks) {
  for (const RobustWeight& w : weightsUnderTest()) {
    if (w.type != WeightFunction::Huber && w.type != WeightFunction::Laplace &&
        w.type != WeightFunction::Tukey) {
      continue;
    }
    SCOPED_TRACE(describe(w));
    for (float sign : {-1.f, 1.f}) {
      const float k = sign * w.param;
      // The floats on either side of the switch.
      const float below = w.rho(std::nextafter(k, 0.f)), above = w.rho(std::nextafter(k, 2.f * k));
      EXPECT_NEAR(below, above, 1e-6 * std::max(1.f, std::abs(above)));
      // One-sided slopes over 0.1 % of k: each is off by h rho''/2 (rho'' jumps at the kink).
      const float h = 1e-3f * w.param;
      const double slope_in = (static_cast<double>(w.rho(k)) - w.rho(k - sign * h)) / h;
      const double slope_out = (static_cast<double>(w.rho(k + sign * h)) - w.rho(k)) / h;
      EXPECT_NEAR(slope_in, slope_out, 2e-3 * std::max(1.0, std::abs(slope_out)));
    }
  }
}

TEST(RobustWeight, SpotValuesOfTheFormulas) {
  const RobustWeight l2 = RobustWeight::withDefaultParam(WeightFunction::L2);
  EXPECT_EQ(l2.weight(123.f), 1.f);
  EXPECT_FLOAT_EQ(l2.rho(3.f), 4.5f);

  const RobustWeight huber{WeightFunction::Huber, 1.5f};
  EXPECT_EQ(huber.weight(0.75f), 1.f);
  EXPECT_EQ(huber.weight(-1.5f), 1.f);
  EXPECT_FLOAT_EQ(huber.weight(3.f), 0.5f);
  EXPECT_FLOAT_EQ(huber.weight(-6.f), 0.25f);
  EXPECT_FLOAT_EQ(huber.rho(1.f), 0.5f);
  EXPECT_FLOAT_EQ(huber.rho(-3.f), 1.5f * (3.f - 0.75f));

  const RobustWeight laplace{WeightFunction::Laplace, 0.01f};
  EXPECT_FLOAT_EQ(laplace.weight(4.f), 0.25f);
  EXPECT_FLOAT_EQ(laplace.weight(-0.005f), 100.f);
  EXPECT_NEAR(laplace.rho(-4.f), 4.0 - 0.005, 1e-6);

  const RobustWeight cauchy{WeightFunction::Cauchy, 2.f};
  EXPECT_FLOAT_EQ(cauchy.weight(2.f), 0.5f);
  EXPECT_FLOAT_EQ(cauchy.weight(-4.f), 0.2f);
  EXPECT_NEAR(cauchy.rho(2.f), 2.0 * std::log(2.0), 2e-6);

  const RobustWeight tukey{WeightFunction::Tukey, 4.f};
  EXPECT_FLOAT_EQ(tukey.weight(4.f / std::sqrt(2.f)), 0.25f);
  EXPECT_EQ(tukey.weight(4.f), 0.f);
  EXPECT_EQ(tukey.weight(-4.0001f), 0.f);
  EXPECT_EQ(tukey.weight(1e6f), 0.f);
  EXPECT_NEAR(tukey.rho(5.f), 16.0 / 6.0, 1e-6);
  EXPECT_NEAR(tukey.rho(4.f), 16.0 / 6.0, 1e-6);

  const RobustWeight t{WeightFunction::StudentT, 5.f};
  EXPECT_FLOAT_EQ(t.weight(std::sqrt(5.f)), 6.f / 10.f);
  EXPECT_FLOAT_EQ(t.weight(-1.f), 1.f);
  EXPECT_NEAR(t.rho(std::sqrt(5.f)), 3.0 * std::log(2.0), 3e-6);
}

TEST(RobustWeight, WeightsAreNonNegativeEvenAndNonIncreasing) {
  for (const RobustWeight& w : weightsUnderTest()) {
    SCOPED_TRACE(describe(w));
    float prev_w = w.weight(0.f);
    float prev_rho = 0.f;
    for (int k = 0; k <= 100000; ++k) {
      const float u = 1e-3f * static_cast<float>(k);  // [0, 100]
      const float wu = w.weight(u);
      ASSERT_TRUE(std::isfinite(wu)) << "u = " << u;
      ASSERT_GE(wu, 0.f) << "u = " << u;
      ASSERT_EQ(wu, w.weight(-u)) << "u = " << u;
      ASSERT_LE(wu, prev_w) << "u = " << u;
      const float r = w.rho(u);
      ASSERT_GE(r, 0.f) << "u = " << u;
      ASSERT_EQ(r, w.rho(-u)) << "u = " << u;
      ASSERT_GE(r, prev_rho) << "u = " << u;
      prev_w = wu;
      prev_rho = r;
    }
    // Extreme but finite residuals, where u * u overflows in float, still give a valid weight.
    for (float u : {1e20f, -1e30f, std::numeric_limits<float>::max()}) {
      const float wu = w.weight(u);
      EXPECT_TRUE(std::isfinite(wu)) << "u = " << u;
      EXPECT_GE(wu, 0.f) << "u = " << u;
      EXPECT_LE(wu, w.weight(100.f)) << "u = " << u;
    }
  }
}

// The loops of the alignment call the kernel of kernels::dispatch directly: the same values
// as RobustWeight's one-at-a-time functions, up to the compiler's contraction of a multiply
// and an add into one FMA, which may differ between the two inlined copies (a few ulp).
TEST(RobustWeight, DispatchedKernelIsTheWeightFunction) {
  for (const RobustWeight& w : weightsUnderTest()) {
    SCOPED_TRACE(describe(w));
    kernels::dispatch(w, [&](auto kern) {
      for (double u_sample : sampleResiduals()) {
        const float u = static_cast<float>(u_sample);
        ASSERT_FLOAT_EQ(kern.weight(u), w.weight(u)) << "u = " << u;
        ASSERT_FLOAT_EQ(kern.rho(u), w.rho(u)) << "u = " << u;
      }
    });
  }
}

TEST(RobustWeight, ValidateRejectsBadParameters) {
  const float bad[] = {0.f, -1.f, std::numeric_limits<float>::quiet_NaN(),
                       std::numeric_limits<float>::infinity()};
  for (WeightFunction t : kAllTypes) {
    for (float p : bad) {
      const RobustWeight w{t, p};
      if (t == WeightFunction::L2) {
        EXPECT_NO_THROW(w.validate()) << "L2 ignores its parameter";
        continue;
      }
      try {
        w.validate();
        ADD_FAILURE() << toString(t) << " accepted param " << p;
      } catch (const std::invalid_argument& e) {
        const std::string msg = e.what();
        EXPECT_NE(msg.find("RobustWeight.param"), std::string::npos) << msg;
        EXPECT_NE(msg.find("> 0"), std::string::npos) << msg;
      }
    }
    EXPECT_NO_THROW((RobustWeight{t, 0.25f}.validate()));
  }
  const RobustWeight invalid_type{static_cast<WeightFunction>(42), 1.f};
  EXPECT_THROW(invalid_type.validate(), std::invalid_argument);
}

TEST(RobustNames, ParseAcceptsDocumentedNamesAndRoundTrips) {
  EXPECT_EQ(parseWeightFunction("l2"), WeightFunction::L2);
  EXPECT_EQ(parseWeightFunction("huber"), WeightFunction::Huber);
  EXPECT_EQ(parseWeightFunction("laplace"), WeightFunction::Laplace);
  EXPECT_EQ(parseWeightFunction("l1"), WeightFunction::Laplace);
  EXPECT_EQ(parseWeightFunction("cauchy"), WeightFunction::Cauchy);
  EXPECT_EQ(parseWeightFunction("tukey"), WeightFunction::Tukey);
  EXPECT_EQ(parseWeightFunction("student_t"), WeightFunction::StudentT);
  EXPECT_EQ(parseWeightFunction("t"), WeightFunction::StudentT);
  EXPECT_EQ(parseWeightFunction("Student-T"), WeightFunction::StudentT);
  EXPECT_EQ(parseWeightFunction("HUBER"), WeightFunction::Huber);
  for (WeightFunction t : kAllTypes) EXPECT_EQ(parseWeightFunction(toString(t)), t);

  EXPECT_EQ(parseScaleEstimator("student_t"), ScaleEstimator::StudentT);
  EXPECT_EQ(parseScaleEstimator("t"), ScaleEstimator::StudentT);
  EXPECT_EQ(parseScaleEstimator("MAD"), ScaleEstimator::MAD);
  EXPECT_EQ(parseScaleEstimator("fixed"), ScaleEstimator::Fixed);
  for (ScaleEstimator s : {ScaleEstimator::StudentT, ScaleEstimator::MAD, ScaleEstimator::Fixed}) {
    EXPECT_EQ(parseScaleEstimator(toString(s)), s);
  }
  EXPECT_STREQ(toString(static_cast<WeightFunction>(42)), "unknown");
  EXPECT_STREQ(toString(static_cast<ScaleEstimator>(42)), "unknown");
}

TEST(RobustNames, ParseRejectsUnknownNamesListingTheValidOnes) {
  for (const char* bad : {"", "l3", "huberr", "student", "gauss", " t"}) {
    try {
      parseWeightFunction(bad);
      ADD_FAILURE() << "accepted weight function '" << bad << "'";
    } catch (const std::invalid_argument& e) {
      const std::string msg = e.what();
      for (const char* valid : {"l2", "huber", "laplace", "cauchy", "tukey", "student_t"}) {
        EXPECT_NE(msg.find(valid), std::string::npos) << msg;
      }
    }
    try {
      parseScaleEstimator(bad);
      ADD_FAILURE() << "accepted scale estimator '" << bad << "'";
    } catch (const std::invalid_argument& e) {
      const std::string msg = e.what();
      for (const char* valid : {"student_t", "mad", "fixed"}) {
        EXPECT_NE(msg.find(valid), std::string::npos) << msg;
      }
    }
  }
}

// --- Scale estimators ---------------------------------------------------------------------

ScaleOptions madOptions() {
  ScaleOptions opt;
  opt.type = ScaleEstimator::MAD;
  return opt;
}

std::vector<float> studentTSamples(std::size_t n, double nu, double scale, unsigned seed) {
  std::mt19937 rng(seed);
  std::student_t_distribution<double> dist(nu);
  std::vector<float> r(n);
  for (float& x : r) x = static_cast<float>(scale * dist(rng));
  return r;
}

std::vector<float> gaussianSamples(std::size_t n, double sigma, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> dist(0.0, sigma);
  std::vector<float> r(n);
  for (float& x : r) x = static_cast<float>(dist(rng));
  return r;
}

/// sqrt of the right-hand side of Kerl et al. 2013, eq. 12, evaluated directly in double.
double eq12(const std::vector<float>& r, double nu, double sigma) {
  double sum = 0.0;
  for (float x : r) {
    const double u = x / sigma;
    sum += static_cast<double>(x) * x * (nu + 1.0) / (nu + u * u);
  }
  return std::sqrt(sum / static_cast<double>(r.size()));
}

TEST(EstimateScale, StudentTRecoversTheScaleOfTDistributedResiduals) {
  std::vector<float> scratch;
  const ScaleOptions opt;  // Student-t, nu = 5
  unsigned seed = 1;
  for (double scale : {0.01, 1.0, 30.0}) {
    const std::vector<float> r = studentTSamples(100000, 5.0, scale, seed++);
    const float sigma = estimateScale(r.data(), r.size(), opt, scratch);
    const double rel_err = std::abs(sigma / scale - 1.0);
    RecordProperty("t_scale_rel_err_" + std::to_string(scale), std::to_string(rel_err));
    EXPECT_LT(rel_err, 0.05) << "true scale " << scale << ", estimate " << sigma;
    // The returned value is the fixed point of eq. 12, whatever the start.
    EXPECT_NEAR(eq12(r, 5.0, sigma), sigma, 5e-5 * sigma);
    for (double start : {1e-3 * scale, 1e3 * scale}) {
      const float other = estimateScale(r.data(), r.size(), opt, scratch, static_cast<float>(start));
      EXPECT_NEAR(other, sigma, 1e-4 * sigma) << "start " << start;
    }
  }
}

// The extrapolated iteration reaches the fixed point of eq. 12 in far fewer passes than the
// plain one (whose error shrinks by about 3 / (nu + 3) = 0.375 per pass for nu = 5).
TEST(EstimateScale, StudentTIterationIsAccelerated) {
  const ScaleOptions opt;  // nu = 5, tolerance 1e-5
  const std::vector<float> r = studentTSamples(20000, 5.0, 0.1, 7);
  std::vector<float> scratch;
  const double fixed = estimateScale(r.data(), r.size(), opt, scratch);
  for (double factor : {1.05, 0.95, 0.8, 1.5}) {
    SCOPED_TRACE("start " + std::to_string(factor) + " x the fixed point");
    int passes = 0;
    const float sigma = iterateStudentTScale(r.size(), factor * fixed, opt, [&](float inv_sigma) {
      ++passes;
      return studentTScalePass(r.data(), r.size(), inv_sigma, opt.nu);
    });
    EXPECT_NEAR(eq12(r, 5.0, sigma), sigma, 2e-5 * sigma);
    EXPECT_NEAR(sigma, fixed, 2e-5 * fixed);
    // Plain passes: about log(1e-5 / start error) / log(0.375), 9 from within 5 %.
    const int plain = static_cast<int>(std::ceil(std::log(1e-5 / std::abs(factor - 1.0)) / std::log(0.375)));
    EXPECT_LE(passes, std::max(4, plain / 2 + 1)) << "plain iteration: about " << plain;
  }
}

TEST(EstimateScale, MadRecoversTheSigmaOfGaussianResiduals) {
  std::vector<float> scratch;
  unsigned seed = 100;
  for (double sigma_true : {0.01, 1.0, 30.0}) {
    const std::vector<float> r = gaussianSamples(100000, sigma_true, seed++);
    const float sigma = estimateScale(r.data(), r.size(), madOptions(), scratch);
    const double rel_err = std::abs(sigma / sigma_true - 1.0);
    RecordProperty("mad_rel_err_" + std::to_string(sigma_true), std::to_string(rel_err));
    EXPECT_LT(rel_err, 0.03) << "true sigma " << sigma_true << ", estimate " << sigma;
  }
}

TEST(EstimateScale, OneStudentTPassIsEquation12) {
  const std::vector<float> r = {0.3f, -1.2f, 2.5f, 0.f, -7.f, 0.05f, 40.f};
  std::vector<float> scratch;
  ScaleOptions opt;
  opt.nu = 3.f;
  opt.max_iterations = 1;
  for (float start : {0.5f, 2.f, 100.f}) {
    const float sigma = estimateScale(r.data(), r.size(), opt, scratch, start);
    EXPECT_NEAR(sigma, eq12(r, 3.0, start), 1e-6 * sigma) << "start " << start;
  }
}

// For residuals of equal magnitude a, a fraction p of them non-zero, eq. 12 has the closed-form
// fixed point sigma = a sqrt((p (nu + 1) - 1) / nu) when p > 1 / (nu + 1), and none (sigma -> 0,
// the result is min_sigma) otherwise.
TEST(EstimateScale, StudentTClosedFormWithZeroResiduals) {
  std::vector<float> scratch;
  const ScaleOptions opt;  // nu = 5: the threshold fraction is 1/6
  const float a = 2.5f;
  for (int nonzero : {100, 50, 30, 10}) {
    std::vector<float> r(100, 0.f);
    for (int i = 0; i < nonzero; ++i) r[static_cast<std::size_t>(i) * 100 / nonzero] = (i % 2 ? a : -a);
    const double p = nonzero / 100.0;
    const float sigma = estimateScale(r.data(), r.size(), opt, scratch);
    SCOPED_TRACE("non-zero fraction " + std::to_string(p));
    if (p * 6.0 > 1.0) {
      EXPECT_NEAR(sigma, a * std::sqrt((p * 6.0 - 1.0) / 5.0), 1e-4 * a);
    } else {
      EXPECT_EQ(sigma, opt.min_sigma);
    }
  }
}

TEST(EstimateScale, EdgeCases) {
  std::vector<float> scratch;
  ScaleOptions t_opt;
  t_opt.min_sigma = 1e-4f;
  ScaleOptions mad_opt = madOptions();
  mad_opt.min_sigma = 1e-4f;
  ScaleOptions fixed_opt;
  fixed_opt.type = ScaleEstimator::Fixed;
  fixed_opt.fixed_sigma = 0.7f;

  // No residuals: min_sigma (Fixed: fixed_sigma); a null pointer is fine when n == 0.
  EXPECT_EQ(estimateScale(nullptr, 0, t_opt, scratch), t_opt.min_sigma);
  EXPECT_EQ(estimateScale(nullptr, 0, t_opt, scratch, 3.f), t_opt.min_sigma);
  EXPECT_EQ(estimateScale(nullptr, 0, mad_opt, scratch), mad_opt.min_sigma);
  EXPECT_EQ(estimateScale(nullptr, 0, fixed_opt, scratch), 0.7f);

  // One residual: the t fixed point is |r| exactly; MAD is 1.4826 |r|.
  const float one = -3.25f;
  EXPECT_NEAR(estimateScale(&one, 1, t_opt, scratch), 3.25f, 1e-4f);
  EXPECT_NEAR(estimateScale(&one, 1, t_opt, scratch, 0.01f), 3.25f, 1e-4f);
  EXPECT_FLOAT_EQ(estimateScale(&one, 1, mad_opt, scratch), 1.4826f * 3.25f);

  // All zeros: no division by zero, the result is min_sigma.
  const std::vector<float> zeros(1000, 0.f);
  for (float start : {-1.f, 2.f}) {
    const float s = estimateScale(zeros.data(), zeros.size(), t_opt, scratch, start);
    EXPECT_EQ(s, t_opt.min_sigma) << "start " << start;
  }
  EXPECT_EQ(estimateScale(zeros.data(), zeros.size(), mad_opt, scratch), mad_opt.min_sigma);

  // Equal magnitudes of both signs: sigma = a for the t scale.
  std::vector<float> pm(999);
  for (std::size_t i = 0; i < pm.size(); ++i) pm[i] = (i % 3 == 0) ? 0.4f : -0.4f;
  EXPECT_NEAR(estimateScale(pm.data(), pm.size(), t_opt, scratch), 0.4f, 1e-5f);
  EXPECT_FLOAT_EQ(estimateScale(pm.data(), pm.size(), mad_opt, scratch), 1.4826f * 0.4f);

  // Median of an even count is the mean of the middle two magnitudes; signs do not matter.
  const std::vector<float> even = {1.f, -4.f, 3.f, -2.f};
  EXPECT_FLOAT_EQ(estimateScale(even.data(), even.size(), mad_opt, scratch), 1.4826f * 2.5f);
  const std::vector<float> odd = {5.f, -1.f, -3.f};
  EXPECT_FLOAT_EQ(estimateScale(odd.data(), odd.size(), mad_opt, scratch), 1.4826f * 3.f);

  // Fixed ignores the residuals.
  EXPECT_EQ(estimateScale(even.data(), even.size(), fixed_opt, scratch), 0.7f);
}

TEST(EstimateScale, HugeResidualsGiveFiniteResults) {
  std::vector<float> r = gaussianSamples(10000, 1.0, 5);
  for (std::size_t i = 0; i < r.size(); i += 100) {
    r[i] = (i % 200 ? 1e30f : -std::numeric_limits<float>::max());
  }
  std::vector<float> scratch;
  const ScaleOptions opt;
  for (float start : {-1.f, 1e-6f, 1e30f}) {
    const float s = estimateScale(r.data(), r.size(), opt, scratch, start);
    ASSERT_TRUE(std::isfinite(s)) << "start " << start;
    // 1% gross outliers (below the breakdown point 1/6) leave the scale of the Gaussian bulk
    // within a factor 1.5 of its outlier-free t-scale of about 0.86.
    EXPECT_GT(s, 0.5f) << "start " << start;
    EXPECT_LT(s, 1.5f) << "start " << start;
  }
  const float mad = estimateScale(r.data(), r.size(), madOptions(), scratch);
  EXPECT_TRUE(std::isfinite(mad));
  EXPECT_NEAR(mad, 1.f, 0.05f);
}

TEST(EstimateScale, ScratchContentsDoNotMatterAndInputIsUntouched) {
  const std::vector<float> r = gaussianSamples(5001, 2.0, 9);
  const std::vector<float> r_copy = r;
  for (const ScaleOptions& opt : {ScaleOptions{}, madOptions()}) {
    std::vector<float> fresh;
    const float expected = estimateScale(r.data(), r.size(), opt, fresh);
    std::vector<float> dirty(20000, std::numeric_limits<float>::quiet_NaN());
    EXPECT_EQ(estimateScale(r.data(), r.size(), opt, dirty), expected);
    std::vector<float> small(3, -5.f);
    EXPECT_EQ(estimateScale(r.data(), r.size(), opt, small), expected);
    EXPECT_EQ(r, r_copy);
  }
}

TEST(EstimateScale, OptionsValidation) {
  std::vector<float> scratch;
  const float r[3] = {1.f, 2.f, 3.f};
  auto expectRejected = [&](const ScaleOptions& opt, const std::string& field) {
    try {
      opt.validate();
      ADD_FAILURE() << "accepted bad " << field;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(field), std::string::npos) << e.what();
    }
    EXPECT_THROW(estimateScale(r, 3, opt, scratch), std::invalid_argument) << field;
  };
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const float inf = std::numeric_limits<float>::infinity();
  for (float nu : {0.f, -2.f, nan, inf}) {
    ScaleOptions opt;
    opt.nu = nu;
    expectRejected(opt, "ScaleOptions.nu");
  }
  {
    ScaleOptions opt;
    opt.max_iterations = 0;
    expectRejected(opt, "ScaleOptions.max_iterations");
  }
  for (float tol : {-1e-3f, nan, inf}) {
    ScaleOptions opt;
    opt.tolerance = tol;
    expectRejected(opt, "ScaleOptions.tolerance");
  }
  for (float min_sigma : {0.f, -1.f, 1e-40f, nan, inf}) {
    ScaleOptions t_opt;
    t_opt.min_sigma = min_sigma;
    expectRejected(t_opt, "ScaleOptions.min_sigma");
    ScaleOptions mad_opt = madOptions();
    mad_opt.min_sigma = min_sigma;
    expectRejected(mad_opt, "ScaleOptions.min_sigma");
  }
  for (float fixed : {0.f, -1.f, nan, inf}) {
    ScaleOptions opt;
    opt.type = ScaleEstimator::Fixed;
    opt.fixed_sigma = fixed;
    expectRejected(opt, "ScaleOptions.fixed_sigma");
  }
  {
    ScaleOptions opt;
    opt.type = static_cast<ScaleEstimator>(42);
    expectRejected(opt, "ScaleOptions.type");
  }
  // Only the fields the chosen estimator uses are checked.
  ScaleOptions mad = madOptions();
  mad.nu = -1.f;
  mad.max_iterations = 0;
  EXPECT_NO_THROW(mad.validate());
  ScaleOptions tol0;
  tol0.tolerance = 0.f;
  EXPECT_NO_THROW(tol0.validate());
  // A null pointer with residuals to read is a caller error.
  EXPECT_THROW(estimateScale(nullptr, 3, ScaleOptions{}, scratch), std::invalid_argument);
  EXPECT_THROW(estimateScale(nullptr, 3, madOptions(), scratch), std::invalid_argument);
}

// --- Gross outliers -------------------------------------------------------------------------
//
// Data: unit Gaussian inliers, a fraction eps replaced by outliers of magnitude U(20, 100) and
// random sign. The t-scale is an M-estimator of scale: its large-sample value s solves
//   (1 - eps) E_N[X^2 / (nu s^2 + X^2)] + eps E_U[O^2 / (nu s^2 + O^2)] = 1 / (nu + 1),
// the expectation form of eq. 12. Each term is bounded by 1, so outliers raise s by a bounded
// factor while eps < 1 / (nu + 1) (the breakdown point); beyond it they can only be balanced
// once s is comparable to the outliers themselves. The test computes s by quadrature and
// bisection (independently of the implementation) and asserts the estimate is within 3% of it
// (the sampling error at n = 1e5 is below 1%), plus the consequences that matter for IRLS.

constexpr double kOutlierLo = 20.0;
constexpr double kOutlierHi = 100.0;

/// Composite Simpson rule of f over [a, b] with m (even) intervals.
template <class F>
double simpson(F f, double a, double b, int m) {
  const double h = (b - a) / m;
  double s = f(a) + f(b);
  for (int i = 1; i < m; ++i) s += f(a + i * h) * (i % 2 ? 4.0 : 2.0);
  return s * h / 3.0;
}

double predictedContaminatedTScale(double nu, double eps) {
  const double pi = std::acos(-1.0);
  auto h = [&](double s) {
    const double c = nu * s * s;
    // E over |X| with X ~ N(0, 1): density 2 phi on [0, inf), truncated at 12.
    const double inl = simpson(
        [&](double x) { return x * x / (c + x * x) * 2.0 * std::exp(-0.5 * x * x) / std::sqrt(2.0 * pi); },
        0.0, 12.0, 4000);
    const double out = simpson([&](double o) { return o * o / (c + o * o); }, kOutlierLo, kOutlierHi, 400) /
                       (kOutlierHi - kOutlierLo);
    return (1.0 - eps) * inl + eps * out - 1.0 / (nu + 1.0);
  };
  // h decreases in s; bisect on log s.
  double lo = 1e-3, hi = 1e3;
  for (int it = 0; it < 100; ++it) {
    const double mid = std::sqrt(lo * hi);
    (h(mid) > 0.0 ? lo : hi) = mid;
  }
  return std::sqrt(lo * hi);
}

struct Contaminated {
  std::vector<float> all;
  std::vector<float> inliers;
};

Contaminated contaminatedGaussian(std::size_t n, double eps, unsigned seed) {
  Contaminated c;
  c.all = gaussianSamples(n, 1.0, seed);
  std::mt19937 rng(seed + 1000);
  std::uniform_real_distribution<double> mag(kOutlierLo, kOutlierHi);
  const std::size_t m = static_cast<std::size_t>(eps * static_cast<double>(n));
  c.inliers.assign(c.all.begin() + static_cast<std::ptrdiff_t>(m), c.all.end());
  for (std::size_t i = 0; i < m; ++i) c.all[i] = static_cast<float>((rng() % 2 ? 1.0 : -1.0) * mag(rng));
  std::shuffle(c.all.begin(), c.all.end(), rng);
  return c;
}

TEST(EstimateScaleOutliers, BelowBreakdownOutliersStayDownweighted) {
  // nu = 5 (breakdown 1/6) with 10% outliers, and nu = 2 (breakdown 1/3) with 20% outliers.
  const struct { float nu; double eps; } cases[] = {{5.f, 0.1}, {2.f, 0.2}};
  std::vector<float> scratch;
  for (const auto& cs : cases) {
    SCOPED_TRACE("nu " + std::to_string(cs.nu) + ", outlier fraction " + std::to_string(cs.eps));
    const Contaminated data = contaminatedGaussian(100000, cs.eps, 21);
    ScaleOptions opt;
    opt.nu = cs.nu;
    const float clean = estimateScale(data.inliers.data(), data.inliers.size(), opt, scratch);
    const float sigma = estimateScale(data.all.data(), data.all.size(), opt, scratch);
    const double predicted = predictedContaminatedTScale(cs.nu, cs.eps);
    RecordProperty("contaminated_nu" + std::to_string(cs.nu) + "_eps" + std::to_string(cs.eps),
                   std::to_string(sigma) + " predicted " + std::to_string(predicted) + " clean " +
                       std::to_string(clean));
    EXPECT_NEAR(sigma, predicted, 0.03 * predicted);
    // The inflation stays below a factor 2 (theory: 1.71 and 1.85 for these cases) ...
    EXPECT_LT(sigma, 2.f * clean);
    // ... so that at this scale even the smallest outlier gets less than 5% of the weight of a
    // typical inlier, which is what IRLS needs from the scale.
    const RobustWeight w{WeightFunction::StudentT, cs.nu};
    EXPECT_LT(w.weight(static_cast<float>(kOutlierLo) / sigma), 0.05f * w.weight(1.f / sigma));
  }
}

TEST(EstimateScaleOutliers, AboveBreakdownOutliersDominateAsTheoryPredicts) {
  // 20% outliers exceed the breakdown point 1/6 of nu = 5: the estimate is then set by the
  // outliers (about 10 times the inlier scale here), not by the inliers. This pins down the
  // documented limitation; for such data use a smaller nu or the MAD.
  const Contaminated data = contaminatedGaussian(100000, 0.2, 22);
  std::vector<float> scratch;
  const ScaleOptions opt;
  const float clean = estimateScale(data.inliers.data(), data.inliers.size(), opt, scratch);
  const float sigma = estimateScale(data.all.data(), data.all.size(), opt, scratch);
  const double predicted = predictedContaminatedTScale(5.0, 0.2);
  RecordProperty("contaminated_nu5_eps0.2",
                 std::to_string(sigma) + " predicted " + std::to_string(predicted) + " clean " +
                     std::to_string(clean));
  EXPECT_NEAR(sigma, predicted, 0.03 * predicted);
  EXPECT_GT(sigma, 5.f * clean);
  // The MAD (breakdown 1/2) stays near the inliers: every outlier lies above the median, so
  // median(|r|) moves to the m with (1 - eps) P(|X| < m) = 1/2, i.e. erf(m / sqrt 2) = 0.625
  // (m = 0.887, MAD = 1.31).
  double lo = 0.0, hi = 5.0;
  for (int it = 0; it < 60; ++it) {
    const double mid = 0.5 * (lo + hi);
    (std::erf(mid / std::sqrt(2.0)) < 0.5 / 0.8 ? lo : hi) = mid;
  }
  const double mad_predicted = 1.4826 * 0.5 * (lo + hi);
  const float mad = estimateScale(data.all.data(), data.all.size(), madOptions(), scratch);
  EXPECT_NEAR(mad, mad_predicted, 0.02 * mad_predicted);
}

}  // namespace
}  // namespace densevo
