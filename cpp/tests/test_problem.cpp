// The per-term state of an alignment: a term registered besides the built-in ones takes part
// in every pass (evaluation, scale, normal equations, cost, covariance scores) with no other
// change; the built-in registration follows the options; a term without information is dropped.
#include "densevo/optim/problem.hpp"

#include "test_scene.hpp"

#include <gtest/gtest.h>

#include <memory>

using namespace densevo;
using Vector6d = Eigen::Matrix<double, 6, 1>;

namespace {

/// A third residual term for the test: the photometric residual and its Jacobian times two.
class DoubledPhotometric final : public ResidualTerm {
 public:
  const char* name() const override { return "doubled_photometric"; }
  std::size_t evaluate(const LevelContext& ctx, const Eigen::Matrix3f& R, const Eigen::Vector3f& t, std::size_t begin,
                       std::size_t end, ResidualBuffer& out, std::size_t out_begin) const override {
    const std::size_t n = PhotometricResidual().evaluate(ctx, R, t, begin, end, out, out_begin);
    for (std::size_t i = out_begin; i < out_begin + n; ++i) {
      out.r[i] *= 2.f;
      for (auto& c : out.j) c[i] *= 2.f;
    }
    return n;
  }
};

struct Pair {
  PinholeCamera cam = test::testCamera(160, 120);
  test::BoxScene scene;
  std::unique_ptr<RgbdFrame> ref, cur;
  SE3d T;
  Pair() {
    Vector6d xi;
    xi << 0.02, -0.01, 0.015, 0.01, -0.01, 0.01;
    ref = test::renderFrame(scene, cam, SE3d());
    cur = test::renderFrame(scene, cam, SE3d::exp(xi).inverse());
    Vector6d off;
    off << 0.005, 0, 0, 0, 0.004, 0;
    T = SE3d::exp(xi) * SE3d::exp(off);
  }
};

TermSpec l2Term(std::shared_ptr<const ResidualTerm> term, float sigma) {
  TermSpec s;
  s.term = std::move(term);
  s.weight = RobustWeight::withDefaultParam(WeightFunction::L2);
  s.scale.type = ScaleEstimator::Fixed;
  s.scale.fixed_sigma = sigma;
  return s;
}

}  // namespace

TEST(AlignmentProblem, RegisteredTermsFollowTheOptions) {
  AlignOptions o;
  std::vector<TermSpec> terms = registeredTerms(o);
  ASSERT_EQ(terms.size(), 1u);
  EXPECT_STREQ(terms[0].term->name(), "photometric");
  o.geometric_weight = 0.5;
  terms = registeredTerms(o);
  ASSERT_EQ(terms.size(), 2u);
  EXPECT_STREQ(terms[1].term->name(), "depth");
  EXPECT_EQ(terms[1].term_weight, 0.5);
  EXPECT_TRUE(terms[1].needs_depth);
  EXPECT_GT(terms[1].min_informative_sigma, 0.f);
}

// With L2 weights and fixed scales 1 and 2, the doubled residual's normal equations, cost and
// scores equal the plain one's exactly (powers of two), so two terms give exactly twice one.
TEST(AlignmentProblem, AThirdTermIsOneClassAndOneRegistration) {
  Pair p;
  AlignOptions o;
  o.brightness = Brightness::None;  // the primary term as registered, without the affine model
  o.levels = 3;
  AlignmentProblem one(*p.ref, *p.cur, o, {l2Term(std::make_shared<PhotometricResidual>(), 1.f)});
  AlignmentProblem two(*p.ref, *p.cur, o,
                       {l2Term(std::make_shared<PhotometricResidual>(), 1.f),
                        l2Term(std::make_shared<DoubledPhotometric>(), 2.f)});
  for (AlignmentProblem* m : {&one, &two}) {
    m->setLevel(1);
    m->evaluate(p.T);
  }
  ASSERT_GT(one.primaryCount(), 300u);
  EXPECT_EQ(two.terms()[1].total, one.primaryCount());
  const NormalEquations a = one.linearize(), b = two.linearize();
  EXPECT_EQ(b.count, 2 * a.count);
  EXPECT_EQ(b.H, 2.0 * a.H);
  EXPECT_EQ(b.b, 2.0 * a.b);
  EXPECT_EQ(b.cost, 2.0 * a.cost);
  EXPECT_EQ(two.terms()[1].sigma, 2.f);
  // The frozen-scale cost of a trial evaluation.
  one.evaluate(p.T, true);
  two.evaluate(p.T, true);
  EXPECT_EQ(two.dataCost(), 2.0 * one.dataCost());
  // Covariance scores: the point's score is the sum over the terms, twice the one term's.
  const Eigen::Matrix<double, 6, 6> M1 = one.scoreCovariance(2), M2 = two.scoreCovariance(2);
  EXPECT_LT((M2 - 4.0 * M1).cwiseAbs().maxCoeff(), 1e-5 * M2.cwiseAbs().maxCoeff());
  ASSERT_NE(two.find("doubled_photometric"), nullptr);
  EXPECT_EQ(two.find("nothing"), nullptr);
}

TEST(AlignmentProblem, ATermWithoutInformationIsDroppedForTheRestOfTheAlignment) {
  Pair p;
  AlignOptions o;
  o.levels = 3;
  TermSpec useless = l2Term(std::make_shared<DoubledPhotometric>(), 1e-3f);
  useless.min_informative_sigma = 1e-2f;  // its fixed scale is below: no information
  AlignmentProblem m(*p.ref, *p.cur, o, {l2Term(std::make_shared<PhotometricResidual>(), 1.f), useless});
  AlignmentProblem plain(*p.ref, *p.cur, o, {l2Term(std::make_shared<PhotometricResidual>(), 1.f)});
  m.setLevel(1);
  plain.setLevel(1);
  m.evaluate(p.T);
  plain.evaluate(p.T);
  EXPECT_GT(m.terms()[1].total, 0u);
  const NormalEquations ne = m.linearize();
  EXPECT_FALSE(m.terms()[1].active);
  EXPECT_EQ(m.terms()[1].total, 0u);
  EXPECT_EQ(ne.H, plain.linearize().H);
  m.setLevel(0);
  m.evaluate(p.T);
  EXPECT_EQ(m.terms()[1].total, 0u);
}

TEST(AlignmentProblem, BadTermsThrow) {
  Pair p;
  AlignOptions o;
  EXPECT_THROW(AlignmentProblem(*p.ref, *p.cur, o, {}), std::invalid_argument);
  TermSpec none;
  EXPECT_THROW(AlignmentProblem(*p.ref, *p.cur, o, {none}), std::invalid_argument);
  TermSpec bad_weight = l2Term(std::make_shared<PhotometricResidual>(), 1.f);
  bad_weight.weight = RobustWeight{WeightFunction::Huber, -1.f};
  EXPECT_THROW(AlignmentProblem(*p.ref, *p.cur, o, {bad_weight}), std::invalid_argument);
}
