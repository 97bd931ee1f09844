// Options of the alignment: validation names the offending option, names round-trip.
#include "densevo/optim/align_options.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <stdexcept>
#include <string>

using namespace densevo;

namespace {

/// The message of the std::invalid_argument that validate() throws for options changed by
/// `edit` ("" when it does not throw).
std::string rejection(const std::function<void(AlignOptions&)>& edit) {
  AlignOptions o;
  edit(o);
  try {
    o.validate();
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "";
}

}  // namespace

TEST(AlignOptions, DefaultsAreValid) { EXPECT_NO_THROW(AlignOptions().validate()); }

TEST(AlignOptions, ValidationNamesTheOption) {
  const std::pair<const char*, std::function<void(AlignOptions&)>> cases[] = {
      {"levels", [](AlignOptions& o) { o.levels = 0; }},
      {"finest_level", [](AlignOptions& o) { o.finest_level = 4; }},
      {"threads", [](AlignOptions& o) { o.threads = 0; }},
      {"max_iterations", [](AlignOptions& o) { o.max_iterations = 0; }},
      {"step_tolerance", [](AlignOptions& o) { o.step_tolerance = -1; }},
      {"lm_lambda_up", [](AlignOptions& o) { o.lm_lambda_up = 1; }},
      {"lm_lambda_down", [](AlignOptions& o) { o.lm_lambda_down = 1; }},
      {"RobustWeight.param", [](AlignOptions& o) { o.weight.param = -1; }},
      {"geometric_weight", [](AlignOptions& o) { o.geometric_weight = -1; }},
      {"prior_information", [](AlignOptions& o) { o.prior_information(0, 0) = -1; }},
      {"prior_information", [](AlignOptions& o) { o.prior_information(0, 1) = 1; }},
      {"min_residuals", [](AlignOptions& o) { o.min_residuals = 5; }},
      {"covariance_window", [](AlignOptions& o) { o.covariance_window = 9; }},
      {"depth_scale.nu", [](AlignOptions& o) { o.depth_scale.nu = 0; }},
      {"brightness_max_gain", [](AlignOptions& o) { o.brightness_max_gain = 1.0; }},
      {"brightness_max_gain", [](AlignOptions& o) { o.brightness_max_gain = std::nan(""); }},
      {"brightness", [](AlignOptions& o) { o.brightness = static_cast<Brightness>(7); }},
      {"brightness_auto_gain", [](AlignOptions& o) { o.brightness_auto_gain = -0.01; }},
      {"brightness_auto_mean", [](AlignOptions& o) { o.brightness_auto_mean = std::nan(""); }},
  };
  for (const auto& c : cases) {
    const std::string msg = rejection(c.second);
    EXPECT_NE(msg.find(c.first), std::string::npos) << c.first << ": got '" << msg << "'";
  }
}

TEST(AlignOptions, NamesRoundTrip) {
  for (Solver s : {Solver::GaussNewton, Solver::LevenbergMarquardt}) EXPECT_EQ(parseSolver(toString(s)), s);
  EXPECT_EQ(parseSolver("levenberg-marquardt"), Solver::LevenbergMarquardt);
  EXPECT_THROW(parseSolver("newton"), std::invalid_argument);
  EXPECT_STREQ(toString(AlignStatus::Inconsistent), "inconsistent");
  EXPECT_STREQ(toString(AlignStatus::NonFiniteStep), "non_finite_step");
  for (Brightness b : {Brightness::None, Brightness::Affine, Brightness::Auto}) EXPECT_EQ(parseBrightness(toString(b)), b);
  EXPECT_THROW(parseBrightness("linear"), std::invalid_argument);
  EXPECT_STREQ(toString(BrightnessStatus::IllConditioned), "ill_conditioned");
  EXPECT_STREQ(toString(BrightnessStatus::OutOfRange), "out_of_range");
  EXPECT_STREQ(toString(BrightnessStatus::Unchanged), "unchanged");
}
