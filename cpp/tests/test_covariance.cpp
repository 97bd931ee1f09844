// The HAC score covariance against its definition: on small cases, the brute-force sum of
// k_ij g_i g_j^T over all pairs of points within the window, for one and two terms, with and
// without a pending step, and bit-identical for any thread count.
#include "densevo/optim/covariance.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

using namespace densevo;
using Matrix6d = Eigen::Matrix<double, 6, 6>;
using Vector6d = Eigen::Matrix<double, 6, 1>;

namespace {

/// A small level: n points at distinct random pixels of a w x h image, in raster order, and
/// terms whose residuals are a random share of the points, written to the chunk segments as the
/// alignment writes them.
struct Case {
  int w = 48, h = 36;
  ReferencePoints pts;
  Chunks chunks;
  struct Term {
    ResidualBuffer buf;
    std::vector<std::size_t> counts;
    ScoreTerm score;
  };
  std::vector<Term> terms;

  Case(std::size_t n_terms, unsigned seed, int threads) {
    std::mt19937 rng(seed);
    std::vector<int> pixels(static_cast<std::size_t>(w * h));
    for (int i = 0; i < w * h; ++i) pixels[i] = i;
    std::shuffle(pixels.begin(), pixels.end(), rng);
    pixels.resize(pixels.size() * 2 / 3);  // holes: pixels without a point
    std::sort(pixels.begin(), pixels.end());
    const std::size_t n = pixels.size();
    pts.x.resize(n), pts.y.resize(n), pts.z.resize(n), pts.intensity.resize(n);
    pts.u.resize(n), pts.v.resize(n);
    for (std::size_t p = 0; p < n; ++p) {
      pts.u[p] = pixels[p] % w;
      pts.v[p] = pixels[p] / w;
      pts.x[p] = pts.y[p] = 0.f, pts.z[p] = 1.f, pts.intensity[p] = 0.f;
    }
    chunks.threads = threads;
    chunks.split(n);
    std::normal_distribution<float> normal(0.f, 1.f);
    std::uniform_real_distribution<float> uni(0.f, 1.f);
    terms.resize(n_terms);
    const RobustWeight kinds[] = {RobustWeight::withDefaultParam(WeightFunction::StudentT),
                                  RobustWeight::withDefaultParam(WeightFunction::Huber)};
    for (std::size_t t = 0; t < n_terms; ++t) {
      Term& term = terms[t];
      term.buf.reserve(n);
      term.counts.assign(chunks.count, 0);
      for (int k = 0; k < chunks.count; ++k) {
        std::size_t out = chunks.begin[k];
        for (std::size_t p = chunks.begin[k]; p < chunks.end[k]; ++p) {
          if (uni(rng) < 0.2f) continue;  // invalid for this term
          term.buf.r[out] = 0.1f * normal(rng);
          for (auto& c : term.buf.j) c[out] = normal(rng);
          term.buf.point[out] = static_cast<std::int32_t>(p);
          ++out;
        }
        term.counts[k] = out - chunks.begin[k];
      }
      term.score = {&term.buf, term.counts.data(), t == 0 ? 0.08f : 0.15f, kinds[t % 2], t == 0 ? 1.0 : 0.4};
    }
  }

  std::vector<ScoreTerm> scores() const {
    std::vector<ScoreTerm> s;
    for (const Term& t : terms) s.push_back(t.score);
    return s;
  }

  /// sum over all pairs (i, j) of points within the window of k_ij g_i g_j^T, in double, with
  /// g_p the sum over the terms of term_weight w(r / sigma) r J / sigma^2 at r + J pending.
  Matrix6d bruteForce(int radius, const float* pending) const {
    std::vector<Vector6d> g(pts.size(), Vector6d::Zero());
    std::vector<bool> has(pts.size(), false);
    for (const Term& t : terms) {
      for (int k = 0; k < chunks.count; ++k) {
        for (std::size_t i = chunks.begin[k]; i < chunks.begin[k] + t.counts[k]; ++i) {
          Vector6d J;
          double r = t.buf.r[i];
          for (int a = 0; a < 6; ++a) {
            J(a) = t.buf.j[a][i];
            if (pending) r += J(a) * pending[a];
          }
          const double s = t.score.sigma;
          const double wi = t.score.weight.weight(static_cast<float>(r / s));
          const std::size_t p = static_cast<std::size_t>(t.buf.point[i]);
          g[p] += t.score.term_weight * wi * r / (s * s) * J;
          has[p] = true;
        }
      }
    }
    auto k1 = [&](int d) { return 1.0 - std::abs(d) / static_cast<double>(radius + 1); };
    Matrix6d M = Matrix6d::Zero();
    for (std::size_t i = 0; i < pts.size(); ++i) {
      if (!has[i]) continue;
      for (std::size_t j = 0; j < pts.size(); ++j) {
        if (!has[j]) continue;
        const int du = pts.u[j] - pts.u[i], dv = pts.v[j] - pts.v[i];
        if (std::abs(du) > radius || std::abs(dv) > radius) continue;
        M += k1(du) * k1(dv) * g[i] * g[j].transpose();
      }
    }
    return M;
  }
};

void expectClose(const Matrix6d& fast, const Matrix6d& exact) {
  const double scale = exact.cwiseAbs().maxCoeff();
  ASSERT_GT(scale, 0.0);
  EXPECT_LT((fast - exact).cwiseAbs().maxCoeff(), 2e-5 * scale) << "fast\n" << fast << "\nexact\n" << exact;
}

}  // namespace

TEST(ScoreCovariance, OneTermIsTheSumOverAllPairs) {
  for (int radius : {1, 2, 3}) {
    SCOPED_TRACE("radius " + std::to_string(radius));
    Case c(1, 5 + radius, 1);
    CovarianceWorkspace ws;
    const Matrix6d fast = scoreCovariance(c.pts, c.w, c.h, c.chunks, c.scores(), nullptr, radius, ws);
    expectClose(fast, c.bruteForce(radius, nullptr));
    EXPECT_EQ(fast, fast.transpose());
  }
}

TEST(ScoreCovariance, TwoTermsAddTheirScoresPerPoint) {
  Case c(2, 17, 1);
  CovarianceWorkspace ws;
  expectClose(scoreCovariance(c.pts, c.w, c.h, c.chunks, c.scores(), nullptr, 2, ws), c.bruteForce(2, nullptr));
}

TEST(ScoreCovariance, APendingStepShiftsTheResiduals) {
  const float pending[6] = {0.01f, -0.02f, 0.005f, 0.003f, -0.001f, 0.002f};
  for (std::size_t n_terms : {std::size_t{1}, std::size_t{2}}) {
    Case c(n_terms, 23, 1);
    CovarianceWorkspace ws;
    const Matrix6d fast = scoreCovariance(c.pts, c.w, c.h, c.chunks, c.scores(), pending, 2, ws);
    expectClose(fast, c.bruteForce(2, pending));
    // And it differs from the unshifted estimate.
    EXPECT_GT((fast - c.bruteForce(2, nullptr)).cwiseAbs().maxCoeff(), 1e-3 * fast.cwiseAbs().maxCoeff());
  }
}

TEST(ScoreCovariance, WorkspaceReuseAndThreadsDoNotChangeTheResult) {
  for (std::size_t n_terms : {std::size_t{1}, std::size_t{2}}) {
    Case one(n_terms, 31, 1), two(n_terms, 31, 2);
    CovarianceWorkspace ws;
    const Matrix6d a = scoreCovariance(one.pts, one.w, one.h, one.chunks, one.scores(), nullptr, 2, ws);
    const Matrix6d again = scoreCovariance(one.pts, one.w, one.h, one.chunks, one.scores(), nullptr, 2, ws);
    CovarianceWorkspace ws2;
    const Matrix6d b = scoreCovariance(two.pts, two.w, two.h, two.chunks, two.scores(), nullptr, 2, ws2);
    EXPECT_EQ(a, again);
    EXPECT_EQ(a, b);
    // pixel_index is back to -1 everywhere between calls.
    EXPECT_TRUE(std::all_of(ws.pixel_index.begin(), ws.pixel_index.end(), [](std::int32_t i) { return i == -1; }));
  }
}

TEST(ScoreCovariance, NoTermsOrNoWindowGiveZero) {
  Case c(1, 3, 1);
  CovarianceWorkspace ws;
  EXPECT_TRUE(scoreCovariance(c.pts, c.w, c.h, c.chunks, {}, nullptr, 2, ws).isZero(0.0));
  EXPECT_TRUE(scoreCovariance(c.pts, c.w, c.h, c.chunks, c.scores(), nullptr, 0, ws).isZero(0.0));
}
