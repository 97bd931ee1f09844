/// @file covariance.cpp
/// The spatial HAC estimate of the score covariance (see covariance.hpp).
#include "densevo/optim/covariance.hpp"

#include "covariance_kernels.hpp"
#include "densevo/simd/dispatch.hpp"
#include "densevo/simd/simd.hpp"

#include <algorithm>
#include <array>

#define DENSEVO_ROWS_NAMESPACE generic
#include "covariance_rows.inc"
#undef DENSEVO_ROWS_NAMESPACE

namespace densevo {
namespace {

/// Floats per score slot (see covariance_kernels.hpp).
constexpr int kS = kernels::kScoreSlot;

/// Centres of the window sums at most (see scoreCovariance).
constexpr std::size_t kCentres = 3000;

// ---- Raw-array kernels ---------------------------------------------------------------------

/// The scores of eight residuals at a time (AVX2 only: the caller's loop is the generic path).
const simd::Kernel<kernels::ScatterScoresFn> kScatterScores8{nullptr,
                                                             DENSEVO_AVX2_KERNEL(kernels::avx2::scatterScores8)};
/// The window sum of one centre (covariance_rows.inc, compiled for both kernel sets).
const simd::Kernel<kernels::AddCentreFn> kAddCentre{&kernels::generic::addCentre,
                                                    DENSEVO_AVX2_KERNEL(kernels::avx2::addCentre)};

/// out[i] = r[i] + J[i] delta over [b, e): the residuals after a step that was taken without
/// being evaluated, summed in the order a = 0..5. Its own function with restrict pointers, so
/// that it vectorises.
void shiftResiduals(const float* __restrict r, const float* __restrict const* J, const float* delta,
                    float* __restrict out, std::size_t b, std::size_t e) {
  const float* __restrict j0 = J[0];
  const float* __restrict j1 = J[1];
  const float* __restrict j2 = J[2];
  const float* __restrict j3 = J[3];
  const float* __restrict j4 = J[4];
  const float* __restrict j5 = J[5];
  const float d0 = delta[0], d1 = delta[1], d2 = delta[2], d3 = delta[3], d4 = delta[4], d5 = delta[5];
  for (std::size_t i = b; i < e; ++i) {
    float ri = r[i];
    ri += j0[i] * d0;
    ri += j1[i] * d1;
    ri += j2[i] * d2;
    ri += j3[i] * d3;
    ri += j4[i] * d4;
    ri += j5[i] * d5;
    out[i] = ri;
  }
}

}  // namespace

Eigen::Matrix<double, 6, 6> scoreCovariance(const ReferencePoints& pts, int w, int h, const Chunks& chunks,
                                            const std::vector<ScoreTerm>& terms, const float* pending, int radius,
                                            CovarianceWorkspace& ws) {
  using Matrix6d = Eigen::Matrix<double, 6, 6>;
  if (terms.empty() || radius < 1) return Matrix6d::Zero();
  radius = std::min(radius, 8);
  const std::size_t npix = static_cast<std::size_t>(w) * h;
  const std::size_t n = pts.size();
  const int nchunks = chunks.count;
  // Scores live in slots of score_field and pixel_index maps a pixel to its slot. With one
  // term a slot is the residual's own index, so the scores are written in order and the points
  // with a score are exactly the residuals of each chunk; with more terms, every term of a
  // point adds into the point's slot.
  const bool by_point = terms.size() > 1;
  const ScoreTerm& first = terms.front();
  std::vector<std::int32_t>& pixel_index = ws.pixel_index;
  // pixel_index is -1 everywhere between calls (the entries set here are reset at the end),
  // so only a larger image than any before needs a fill of the whole image.
  if (pixel_index.size() < npix) pixel_index.assign(npix, -1);
  // Only further terms add to a point's score, so only then are the slots zeroed first;
  // otherwise every slot read is written first. Slot s starts at slots + kS s, and slot -1
  // (the first one) is all zeros: a pixel_index entry of -1 (no score) then reads zeros,
  // without a branch.
  ws.score_field.resize(kS * (n + 1));
  std::fill(ws.score_field.begin(), ws.score_field.begin() + kS, 0.f);
  float* const slots = ws.score_field.data() + kS;
  if (by_point) {
    chunks.run([&](int k) { std::fill(slots + kS * chunks.begin[k], slots + kS * chunks.end[k], 0.f); });
  }
  std::size_t longest = 0;
  for (const ScoreTerm& t : terms) longest = std::max(longest, t.buf->r.size());
  ws.weighted.resize(longest);
  const bool shifted = pending && std::any_of(pending, pending + 6, [](float x) { return x != 0.f; });
  bool first_term = true;
  for (const ScoreTerm& term : terms) {
    const ResidualBuffer& buf = *term.buf;
    const float inv = 1.f / term.sigma;
    const float scale = static_cast<float>(term.term_weight) * inv * inv;
    const bool add = !first_term;
    first_term = false;
    kernels::dispatch(term.weight, [&](auto kern) {
      // Chunks hold disjoint point ranges, so their writes never overlap.
      chunks.run([&](int k) {
        const std::size_t b = chunks.begin[k], e = b + term.counts[k];
        float* __restrict wr = ws.weighted.data();
        const float* __restrict r = buf.r.data();
        const float* __restrict J[6] = {buf.j[0].data(), buf.j[1].data(), buf.j[2].data(),
                                        buf.j[3].data(), buf.j[4].data(), buf.j[5].data()};
        if (term.weighted) {
          std::copy(term.weighted + b, term.weighted + e, wr + b);
        } else if (shifted) {
          shiftResiduals(r, J, pending, wr, b, e);
          for (std::size_t i = b; i < e; ++i) wr[i] = kern.weight(wr[i] * inv) * scale * wr[i];  // vectorises
        } else {
          for (std::size_t i = b; i < e; ++i) wr[i] = kern.weight(r[i] * inv) * scale * r[i];  // vectorises
        }
        const std::int32_t* __restrict point = buf.point.data();
        const std::int32_t* __restrict pu = pts.u.data();
        const std::int32_t* __restrict pv = pts.v.data();
        float* __restrict field = slots;
        std::int32_t* __restrict index = pixel_index.data();
        const kernels::ScatterScoresFn scatter8 = add ? nullptr : kScatterScores8.get();
        const float* const Jk[6] = {J[0], J[1], J[2], J[3], J[4], J[5]};
        const std::size_t done =
            scatter8 ? scatter8(wr, Jk, point, by_point ? point : nullptr, pu, pv, w, field, index, b, e) : b;
        for (std::size_t i = done; i < e; ++i) {
          const std::int32_t p = point[i];
          const std::size_t slot = by_point ? static_cast<std::size_t>(p) : i;
          float* g = field + kS * slot;
          const float wi = wr[i];
          if (add) {
            for (int a = 0; a < 6; ++a) g[a] += wi * J[a][i];
          } else {
            for (int a = 0; a < 6; ++a) g[a] = wi * J[a][i];
            g[6] = g[7] = 0.f;
          }
          index[static_cast<std::size_t>(pv[p]) * w + pu[p]] = static_cast<std::int32_t>(slot);
        }
      });
    });
  }
  // M = sum_i g_i h_i^T with h_i = sum_j k_ij g_j over the full window around i. The sum over
  // i is estimated from an evenly spaced subset of at most kCentres points, scaled by (all
  // points / subset): unbiased, and the cost no longer grows with the resolution.
  const float norm = static_cast<float>(radius + 1);
  float kw[9];
  for (int d = 0; d <= radius; ++d) kw[d] = 1.f - static_cast<float>(d) / norm;
  auto has_score = [&](std::size_t p) { return pixel_index[static_cast<std::size_t>(pts.v[p]) * w + pts.u[p]] >= 0; };
  // Points with a score, per chunk of the point range: the residuals of the first term's
  // chunk, or (with more terms) counted. The centres are every stride-th of them in point
  // order, whatever the chunking.
  std::vector<std::size_t> seen_before(nchunks + 1, 0);
  if (by_point) {
    chunks.run([&](int k) {
      std::size_t c = 0;
      for (std::size_t p = chunks.begin[k]; p < chunks.end[k]; ++p) c += has_score(p) ? 1 : 0;
      seen_before[k + 1] = c;
    });
  } else {
    for (int k = 0; k < nchunks; ++k) seen_before[k + 1] = first.counts[k];
  }
  for (int k = 0; k < nchunks; ++k) seen_before[k + 1] += seen_before[k];
  const std::size_t valid = seen_before[nchunks];
  const std::size_t stride = std::max<std::size_t>(1, valid / kCentres);
  // Kernel weight of each window offset, row by row: k(du, dv) = k(du) k(dv).
  const int span = 2 * radius + 1;
  float kk_table[17 * 17];
  for (int dv = -radius; dv <= radius; ++dv)
    for (int du = -radius; du <= radius; ++du)
      kk_table[(dv + radius) * span + du + radius] = kw[dv < 0 ? -dv : dv] * kw[du < 0 ? -du : du];
  // Double accumulators (float sums of many products lost positive semi-definiteness), a row
  // of 6 padded to 8 so that a centre's outer product is six vector multiply-adds.
  struct alignas(64) CentreSums {  // one chunk's, a cache line apart from the next chunk's
    std::array<double, 6 * kS> m;
  };
  std::vector<CentreSums> Mk(nchunks);
  std::vector<std::size_t> centres_k(nchunks, 0);
  const std::int32_t* index = pixel_index.data();
  chunks.run([&](int k) {
    std::array<double, 6 * kS>& Md = Mk[k].m;
    Md.fill(0.0);
    const kernels::AddCentreFn addCentre = kAddCentre.get();
    // Centres are the points with a score whose rank (in point order) is a multiple of
    // stride: skip counts those before the next one.
    std::size_t skip = (stride - seen_before[k] % stride) % stride;
    if (!by_point) {  // the slots of chunk k are its residuals, in point order
      const std::size_t b = chunks.begin[k], e = b + first.counts[k];
      for (std::size_t i = b + skip; i < e; i += stride) {
        const std::int32_t p = first.buf->point[i];
        addCentre(slots, index, w, h, radius, kk_table, pts.u[p], pts.v[p], slots + kS * i, Md.data());
        ++centres_k[k];
      }
      return;
    }
    for (std::size_t p = chunks.begin[k]; p < chunks.end[k]; ++p) {
      if (!has_score(p)) continue;
      if (skip > 0) {
        --skip;
        continue;
      }
      skip = stride - 1;
      addCentre(slots, index, w, h, radius, kk_table, pts.u[p], pts.v[p], slots + kS * p, Md.data());
      ++centres_k[k];
    }
  });
  // Back to -1 everywhere for the next call.
  chunks.run([&](int k) {
    if (!by_point) {
      const std::size_t b = chunks.begin[k], e = b + first.counts[k];
      for (std::size_t i = b; i < e; ++i) {
        const std::int32_t p = first.buf->point[i];
        pixel_index[static_cast<std::size_t>(pts.v[p]) * w + pts.u[p]] = -1;
      }
      return;
    }
    for (std::size_t p = chunks.begin[k]; p < chunks.end[k]; ++p)
      pixel_index[static_cast<std::size_t>(pts.v[p]) * w + pts.u[p]] = -1;
  });
  double Md[36] = {};
  std::size_t centres = 0;
  for (int k = 0; k < nchunks; ++k) {  // fixed order: deterministic
    for (int a = 0; a < 6; ++a)
      for (int c = 0; c < 6; ++c) Md[6 * a + c] += Mk[k].m[kS * a + c];
    centres += centres_k[k];
  }
  const Matrix6d X = Eigen::Map<const Eigen::Matrix<double, 6, 6, Eigen::RowMajor>>(Md);
  const double scale = centres ? static_cast<double>(valid) / static_cast<double>(centres) : 0.0;
  return 0.5 * scale * (X + X.transpose());
}

}  // namespace densevo
