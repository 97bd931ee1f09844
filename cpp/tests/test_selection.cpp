// Reference point selection (selectReferencePoints, odometry/frame.hpp): the adaptive rule's
// invariance to contrast and offset, its spread over the image, its point budget, its
// independence of the thread count, and its parameters.
#include "densevo/image/pyramid.hpp"
#include "densevo/odometry/frame.hpp"
#include "densevo/optim/align_options.hpp"

#include "test_scene.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <random>
#include <string>
#include <vector>

using namespace densevo;

namespace {

using Vector6d = Eigen::Matrix<double, 6, 1>;

SelectionParams adaptive(float density = 1.f) { return test::adaptiveSelection(density); }

/// The pyramid of a view of the test box, with intensity I' = gain I + offset plus Gaussian
/// noise of sigma 1/255 (the same noise for every gain: the same seed), so that a low gain
/// also lowers the signal-to-noise ratio, as a darker exposure does.
struct Pyramid {
  std::vector<Image<float>> I, Z;
  std::vector<PinholeCamera> cam;
  Pyramid(float gain, float offset, int levels = 4) {
    const PinholeCamera c0 = test::testCamera(320, 240);
    Image<float> I0, Z0;
    test::BoxScene().render(c0, SE3d::exp((Vector6d() << 0.05, -0.02, 0.1, 0.03, -0.05, 0.02).finished()), I0, Z0, 2);
    std::mt19937 rng(7);
    std::normal_distribution<float> noise(0.f, 1.f / 255.f);
    for (int v = 0; v < I0.height(); ++v)
      for (int u = 0; u < I0.width(); ++u) I0(u, v) = gain * I0(u, v) + offset + noise(rng);
    I.push_back(std::move(I0));
    Z.push_back(std::move(Z0));
    cam.push_back(c0);
    for (int l = 1; l < levels; ++l) {
      I.push_back(downsampleIntensity(I.back().view()));
      Z.push_back(downsampleDepth(Z.back().view()));
      cam.push_back(c0.atLevel(l));
    }
  }
  std::size_t count(int l, const SelectionParams& p) const {
    return selectReferencePoints(I[l].view(), Z[l].view(), cam[l], p).size();
  }
};

/// Level-l parameters as the alignment makes them (AlignOptions::selectionAt).
SelectionParams atLevel(SelectionRule rule, int l) {
  AlignOptions o;
  o.selection = rule;
  o.selection_block_factor = 0.5f;
  o.selection_floor = 0.25f;
  o.selection_density = 0.15f;
  return o.selectionAt(l, false);
}

double ratio(std::size_t a, std::size_t b) {
  return a > b ? static_cast<double>(a) / static_cast<double>(b) : static_cast<double>(b) / static_cast<double>(a);
}

bool samePoints(const ReferencePoints& a, const ReferencePoints& b) {
  auto same = [](const auto& x, const auto& y) {
    return x.size() == y.size() && std::memcmp(x.data(), y.data(), x.size() * sizeof(x[0])) == 0;
  };
  return same(a.x, b.x) && same(a.y, b.y) && same(a.z, b.z) && same(a.intensity, b.intensity) && same(a.u, b.u) &&
         same(a.v, b.v);
}

}  // namespace

TEST(Selection, AdaptiveCountChangesByLessThanTwiceUnderContrastAndOffset) {
  const Pyramid full(1.f, 0.f), low(0.3f, 0.f), low_offset(0.3f, 0.4f);
  bool threshold_broke = false;
  for (int l = 0; l < 4; ++l) {
    SCOPED_TRACE("level " + std::to_string(l));
    const SelectionParams a = atLevel(SelectionRule::Adaptive, l);
    const std::size_t n = full.count(l, a);
    EXPECT_GT(n, full.I[l].size() / 20);  // not vacuous
    EXPECT_LT(ratio(n, low.count(l, a)), 2.0);
    EXPECT_LT(ratio(n, low_offset.count(l, a)), 2.0);
    // The fixed threshold is not invariant: this scene is one that shows it.
    const SelectionParams t = atLevel(SelectionRule::Threshold, l);
    if (ratio(full.count(l, t), std::max<std::size_t>(low.count(l, t), 1)) > 2.0) threshold_broke = true;
  }
  EXPECT_TRUE(threshold_broke);
}

TEST(Selection, AdaptiveIsExactlyInvariantToGainAndOffsetWithoutNoise) {
  // Without noise, I -> 0.5 I + 0.25 is exact in float (a power of two and a dyadic offset of
  // values in [0.1, 0.9]) and scales every gradient, median and mean by 0.5: the same pixels.
  const PinholeCamera cam = test::testCamera(320, 240);
  Image<float> I, Z;
  test::BoxScene().render(cam, SE3d(), I, Z, 2);
  Image<float> J(I.width(), I.height());
  for (int v = 0; v < I.height(); ++v)
    for (int u = 0; u < I.width(); ++u) J(u, v) = 0.5f * I(u, v) + 0.25f;
  for (float density : {1.f, 0.1f}) {
    const ReferencePoints a = selectReferencePoints(I.view(), Z.view(), cam, adaptive(density));
    const ReferencePoints b = selectReferencePoints(J.view(), Z.view(), cam, adaptive(density));
    EXPECT_GT(a.size(), 3000u);
    ASSERT_EQ(a.size(), b.size());
    EXPECT_EQ(0, std::memcmp(a.u.data(), b.u.data(), a.size() * sizeof(a.u[0])));
    EXPECT_EQ(0, std::memcmp(a.v.data(), b.v.data(), a.size() * sizeof(a.v[0])));
  }
}

namespace {

/// A 258x194 image of 16x12 blocks of 16x16 pixels inside the one-pixel border (where the
/// selection's blocks lie), with depth 2 m everywhere: a sinusoid whose amplitude grows from
/// 0.02 on the left to 0.2 on the right (so that neighbouring blocks join without a step),
/// except in every fifth block, which is flat.
struct Blocks {
  static constexpr int kB = 16, kNx = 16, kNy = 12;
  Image<float> I{kB * kNx + 2, kB * kNy + 2}, Z{kB * kNx + 2, kB * kNy + 2, 2.f};
  PinholeCamera cam = test::testCamera(kB * kNx + 2, kB * kNy + 2);
  static bool flat(int bx, int by) { return (bx + kNx * by) % 5 == 0; }
  Blocks() {
    for (int v = 0; v < I.height(); ++v)
      for (int u = 0; u < I.width(); ++u) {
        const int bx = std::clamp(u - 1, 0, kB * kNx - 1) / kB, by = std::clamp(v - 1, 0, kB * kNy - 1) / kB;
        const float amp = 0.02f * std::pow(10.f, static_cast<float>(u) / static_cast<float>(I.width()));
        I(u, v) = flat(bx, by) ? 0.5f : 0.5f + amp * std::sin(0.9f * u + 0.5f * v);
      }
  }
  /// Points per block, inside its one-pixel rim (the central differences of rim pixels see
  /// the neighbouring block).
  std::vector<int> perBlock(const ReferencePoints& pts) const {
    std::vector<int> n(kNx * kNy, 0);
    auto inner = [](int x) { return (x - 1) % kB >= 1 && (x - 1) % kB <= kB - 2; };
    for (std::size_t i = 0; i < pts.size(); ++i)
      if (inner(pts.u[i]) && inner(pts.v[i])) ++n[(pts.u[i] - 1) / kB + kNx * ((pts.v[i] - 1) / kB)];
    return n;
  }
};

}  // namespace

TEST(Selection, EveryTexturedBlockGetsPointsAndFlatOnesNone) {
  const Blocks s;
  for (float density : {1.f, 0.1f}) {
    SCOPED_TRACE("density " + std::to_string(density));
    SelectionParams p = adaptive(density);
    p.block = Blocks::kB;
    const ReferencePoints pts = selectReferencePoints(s.I.view(), s.Z.view(), s.cam, p);
    const std::vector<int> n = s.perBlock(pts);
    for (int by = 0; by < Blocks::kNy; ++by)
      for (int bx = 0; bx < Blocks::kNx; ++bx) {
        const int k = n[bx + Blocks::kNx * by];
        if (Blocks::flat(bx, by))
          EXPECT_EQ(k, 0) << bx << ", " << by;
        else
          EXPECT_GE(k, density < 1.f ? 4 : 20) << bx << ", " << by;  // of 196 inner pixels
      }
    if (density < 1.f) {
      // The budget: at most about 10 % of every block (sampled on a quarter of its pixels), 8 %
      // of the image with the flat blocks.
      const double share = static_cast<double>(pts.size()) / static_cast<double>(s.I.size());
      EXPECT_GT(share, 0.06);
      EXPECT_LT(share, 0.11);
    }
  }
  // The fixed threshold keeps only the strong blocks.
  const ReferencePoints fixed = selectReferencePoints(s.I.view(), s.Z.view(), s.cam, SelectionParams{0.025f, false});
  int empty_textured = 0;
  const std::vector<int> n = s.perBlock(fixed);
  for (int b = 0; b < Blocks::kNx * Blocks::kNy; ++b)
    if (!Blocks::flat(b % Blocks::kNx, b / Blocks::kNx) && n[b] == 0) ++empty_textured;
  EXPECT_GT(empty_textured, 15);
}

TEST(Selection, AdaptiveIsTheSameForAnyThreadCountAndWithTheDepthTerm) {
  const Pyramid p(1.f, 0.f, 1);
  for (bool depth_term : {false, true})
    for (float density : {1.f, 0.05f}) {
      SelectionParams a = adaptive(density);
      a.depth_term = depth_term;
      const ReferencePoints one = selectReferencePoints(p.I[0].view(), p.Z[0].view(), p.cam[0], a, 1);
      EXPECT_GT(one.size(), 2000u);
      for (int threads : {2, 7}) EXPECT_TRUE(samePoints(one, selectReferencePoints(p.I[0].view(), p.Z[0].view(), p.cam[0], a, threads)));
      if (depth_term) {
        // Every pixel of even (u, v) with a depth gradient is kept besides the textured ones.
        a.depth_term = false;
        EXPECT_GT(one.size(), selectReferencePoints(p.I[0].view(), p.Z[0].view(), p.cam[0], a).size());
      }
    }
}

TEST(Selection, NoDepthOrNoTextureSelectsNothing) {
  const PinholeCamera cam = test::testCamera(64, 48);
  Image<float> I(64, 48, 0.5f), Z(64, 48, 2.f), none(64, 48, NAN);
  EXPECT_EQ(selectReferencePoints(I.view(), Z.view(), cam, adaptive()).size(), 0u);
  for (int v = 0; v < 48; ++v)
    for (int u = 0; u < 64; ++u) I(u, v) = 0.5f + 0.1f * std::sin(0.7f * u + 0.3f * v);
  EXPECT_GT(selectReferencePoints(I.view(), Z.view(), cam, adaptive()).size(), 500u);
  EXPECT_EQ(selectReferencePoints(I.view(), none.view(), cam, adaptive()).size(), 0u);
}

TEST(Selection, ParametersAreValidatedAndNamed) {
  EXPECT_EQ(parseSelectionRule("adaptive"), SelectionRule::Adaptive);
  EXPECT_EQ(parseSelectionRule(toString(SelectionRule::Threshold)), SelectionRule::Threshold);
  EXPECT_THROW(parseSelectionRule("dso"), std::invalid_argument);
  const Pyramid p(1.f, 0.f, 1);
  auto rejects = [&](SelectionParams s, const char* name) {
    try {
      selectReferencePoints(p.I[0].view(), p.Z[0].view(), p.cam[0], s);
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(name), std::string::npos) << e.what();
      return;
    }
    ADD_FAILURE() << name << " accepted";
  };
  SelectionParams s = adaptive();
  s.block = 1;
  rejects(s, "selection_block");
  s = adaptive();
  s.floor = 0;
  rejects(s, "selection_floor");
  s = adaptive();
  s.density = 0;
  rejects(s, "selection_density");
  s = adaptive();
  s.block_factor = -1;
  rejects(s, "selection_block_factor");

  AlignOptions o;
  o.selection_density = 1.5f;
  EXPECT_THROW(o.validate(), std::invalid_argument);
  o = AlignOptions();
  o.selection_block = 1;
  EXPECT_THROW(o.validate(), std::invalid_argument);
  // Per level: the same image regions (blocks halved down to 8 pixels) and the same budget in
  // points (a fraction of level 0's pixels).
  o = AlignOptions();
  o.selection = SelectionRule::Adaptive;
  o.selection_density = 0.1f;
  o.selection_block = 32;
  EXPECT_EQ(o.selectionAt(0, false).block, 32);
  EXPECT_EQ(o.selectionAt(1, false).block, 16);
  EXPECT_EQ(o.selectionAt(3, false).block, 8);
  EXPECT_FLOAT_EQ(o.selectionAt(1, false).density, 0.4f);
  EXPECT_FLOAT_EQ(o.selectionAt(2, false).density, 1.f);
  EXPECT_FLOAT_EQ(o.selectionAt(2, false).min_gradient, 0.25f * o.min_gradient);
}
