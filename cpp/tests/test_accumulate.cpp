// The accumulation passes against sums in double: robust cost, weighted normal equations of
// raw arrays (whole blocks, lanes and tails), and the chunked reduction (bit-identical for any
// thread count).
#include "densevo/optim/accumulate.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

using namespace densevo;

namespace {

struct Residuals {
  std::vector<float> r;
  std::vector<float> j[6];
  explicit Residuals(std::size_t n, unsigned seed) : r(n) {
    std::mt19937 rng(seed);
    std::normal_distribution<float> normal(0.f, 1.f);
    for (float& x : r) x = 0.05f * normal(rng);
    for (auto& c : j) {
      c.resize(n);
      for (float& x : c) x = normal(rng);
    }
  }
  const float* J[6] = {};
  const float* const* cols() {
    for (int a = 0; a < 6; ++a) J[a] = j[a].data();
    return J;
  }
};

std::vector<RobustWeight> weights() {
  return {RobustWeight::withDefaultParam(WeightFunction::L2), RobustWeight::withDefaultParam(WeightFunction::Huber),
          RobustWeight::withDefaultParam(WeightFunction::Laplace), RobustWeight::withDefaultParam(WeightFunction::Cauchy),
          RobustWeight::withDefaultParam(WeightFunction::Tukey), RobustWeight::withDefaultParam(WeightFunction::StudentT)};
}

}  // namespace

TEST(Accumulate, NormalEquationsAreTheWeightedSums) {
  const float sigma = 0.04f;
  const double tw = 0.7;
  // Sizes: below one lane group, whole groups, a tail, several blocks of 1024.
  for (std::size_t n : {std::size_t{0}, std::size_t{5}, std::size_t{16}, std::size_t{1024}, std::size_t{3001}}) {
    Residuals res(n, 3 + static_cast<unsigned>(n));
    for (const RobustWeight& w : weights()) {
      SCOPED_TRACE(std::string(toString(w.type)) + " n=" + std::to_string(n));
      NormalEquations ne;
      accumulateNormalEquations(res.r.data(), res.cols(), n, sigma, w, tw, ne);
      ne.symmetrize();
      Eigen::Matrix<double, 6, 6> H = Eigen::Matrix<double, 6, 6>::Zero();
      Eigen::Matrix<double, 6, 1> b = Eigen::Matrix<double, 6, 1>::Zero();
      Eigen::Matrix<double, 6, 1> babs = Eigen::Matrix<double, 6, 1>::Zero();  // sum of |terms|
      double cost = 0;
      for (std::size_t i = 0; i < n; ++i) {
        const float u = res.r[i] / sigma;
        const double wi = static_cast<double>(w.weight(u)) * tw / (static_cast<double>(sigma) * sigma);
        Eigen::Matrix<double, 6, 1> Ji;
        for (int a = 0; a < 6; ++a) Ji(a) = res.j[a][i];
        H += wi * Ji * Ji.transpose();
        b += wi * res.r[i] * Ji;
        babs += (wi * res.r[i] * Ji).cwiseAbs();
        cost += static_cast<double>(w.rho(u)) * tw;
      }
      EXPECT_EQ(ne.count, n);
      // Float sums of blocks of 1024: relative errors of a few 1e-7 of the sums of magnitudes.
      const double hs = std::max(1.0, H.cwiseAbs().maxCoeff()), bs = std::max(1e-9, babs.maxCoeff());
      EXPECT_LE((ne.H - H).cwiseAbs().maxCoeff(), 1e-5 * hs);
      EXPECT_LE((ne.b - b).cwiseAbs().maxCoeff(), 1e-5 * bs);
      EXPECT_NEAR(ne.cost, cost, 1e-5 * std::max(1.0, cost));
      EXPECT_NEAR(robustCost(res.r.data(), n, sigma, w, tw), cost, 1e-5 * std::max(1.0, cost));
    }
  }
}

TEST(Accumulate, BrightnessBlockIsTheWeightedSumsOfIntensityAndOne) {
  const float sigma = 0.04f;
  const double tw = 0.7;
  for (std::size_t n : {std::size_t{5}, std::size_t{16}, std::size_t{1024}, std::size_t{3001}}) {
    Residuals res(n, 11 + static_cast<unsigned>(n));
    std::vector<float> i1(n);
    std::mt19937 rng(5);
    std::uniform_real_distribution<float> uniform(0.f, 1.f);
    for (float& x : i1) x = uniform(rng);
    for (const RobustWeight& w : weights()) {
      SCOPED_TRACE(std::string(toString(w.type)) + " n=" + std::to_string(n));
      NormalEquations ne, plain;
      accumulateNormalEquations(res.r.data(), res.cols(), n, sigma, w, tw, ne, i1.data());
      accumulateNormalEquations(res.r.data(), res.cols(), n, sigma, w, tw, plain);
      ne.symmetrize();
      plain.symmetrize();
      EXPECT_EQ(ne.H, plain.H);  // the pose block is unchanged
      EXPECT_EQ(ne.b, plain.b);
      EXPECT_TRUE(plain.H_pa.isZero(0.0) && plain.H_aa.isZero(0.0) && plain.b_a.isZero(0.0));
      Eigen::Matrix<double, 6, 2> Hpa = Eigen::Matrix<double, 6, 2>::Zero(), Habs = Hpa;
      Eigen::Matrix2d Haa = Eigen::Matrix2d::Zero();
      Eigen::Vector2d ba = Eigen::Vector2d::Zero(), babs = ba;
      for (std::size_t i = 0; i < n; ++i) {
        const double wi =
            static_cast<double>(w.weight(res.r[i] / sigma)) * tw / (static_cast<double>(sigma) * sigma);
        Eigen::Matrix<double, 6, 1> Ji;
        for (int a = 0; a < 6; ++a) Ji(a) = res.j[a][i];
        const Eigen::Vector2d K(i1[i], 1.0);
        Hpa += wi * Ji * K.transpose();
        Habs += (wi * Ji * K.transpose()).cwiseAbs();
        Haa += wi * K * K.transpose();
        ba += wi * res.r[i] * K;
        babs += (wi * res.r[i] * K).cwiseAbs();
      }
      EXPECT_LE((ne.H_pa - Hpa).cwiseAbs().maxCoeff(), 1e-5 * std::max(1e-9, Habs.maxCoeff()));
      EXPECT_LE((ne.H_aa - Haa).cwiseAbs().maxCoeff(), 1e-5 * std::max(1e-9, Haa.cwiseAbs().maxCoeff()));
      EXPECT_LE((ne.b_a - ba).cwiseAbs().maxCoeff(), 1e-5 * std::max(1e-9, babs.maxCoeff()));
      EXPECT_EQ(ne.H_aa(0, 1), ne.H_aa(1, 0));
    }
  }
}

TEST(Accumulate, ChunksAreReducedInAFixedOrderWhateverTheThreads) {
  const std::size_t n = 20000;
  Residuals res(n, 9);
  ResidualBuffer buf;
  buf.reserve(n);
  buf.r = res.r;
  for (int a = 0; a < 6; ++a) buf.j[a] = res.j[a];
  Chunks chunks;
  chunks.split(n);
  // Each chunk keeps a different share of its segment (the gaps of dropped residuals).
  std::vector<std::size_t> counts(chunks.count);
  std::size_t total = 0;
  for (int k = 0; k < chunks.count; ++k) {
    counts[k] = (chunks.end[k] - chunks.begin[k]) * static_cast<std::size_t>(k % 5 + 5) / 10;
    total += counts[k];
  }
  const RobustWeight w = RobustWeight::withDefaultParam(WeightFunction::StudentT);
  std::vector<NormalEquations> parts;
  chunks.threads = 1;
  const NormalEquations one = accumulateChunks(buf, chunks, counts.data(), 0.05f, w, 1.0, parts);
  chunks.threads = 2;
  const NormalEquations two = accumulateChunks(buf, chunks, counts.data(), 0.05f, w, 1.0, parts);
  EXPECT_EQ(one.count, total);
  EXPECT_EQ(one.H, two.H);
  EXPECT_EQ(one.b, two.b);
  EXPECT_EQ(one.cost, two.cost);
  EXPECT_EQ(one.H, one.H.transpose());
  // The same as the segments one after another.
  NormalEquations serial;
  for (int k = 0; k < chunks.count; ++k) {
    const std::size_t b = chunks.begin[k];
    const float* J[6];
    for (int a = 0; a < 6; ++a) J[a] = buf.j[a].data() + b;
    NormalEquations part;
    accumulateNormalEquations(buf.r.data() + b, J, counts[k], 0.05f, w, 1.0, part);
    serial += part;
  }
  serial.symmetrize();
  EXPECT_EQ(one.H, serial.H);
  EXPECT_EQ(one.b, serial.b);
}
