/// @file accumulate.cpp
/// Robust cost and weighted normal equations of residual arrays (see accumulate.hpp).
#include "densevo/optim/accumulate.hpp"

#include <algorithm>
#include <cstring>

namespace densevo {
namespace {

// ---- Vector lanes of the accumulation (GCC/Clang vector extension) ------------------------

/// Eight lanes of float (one AVX register).
typedef float V8 __attribute__((vector_size(8 * sizeof(float))));

inline V8 load8(const float* p) {
  V8 v;
  std::memcpy(&v, p, sizeof(v));
  return v;
}

/// Rows A and B of the 6x6 normal matrix (entries (A, c >= A), (B, c >= B)) and entries A and
/// B of the gradient, over the lanes [8 half, 8 half + 8) of every group of 16 residuals among
/// the first `n` of a block: the sums of eight lanes stay in registers through the block
/// (all 27 sums of 16 lanes at once do not fit, and were added to memory for every residual).
/// Each lane sums the same products, in the same order, as one pass over all 27 would.
/// Raw arrays only: w, wr (weights and weighted residuals), J[0..5], acc[27][16].
template <int A, int B>
void accumulateRows(const float* w, const float* wr, const float* const* J, std::size_t n, int half,
                    float (*acc)[16]) {
  static_assert(A < B, "rows in increasing order");
  constexpr int kA = 6 * A - A * (A - 1) / 2, kB = 6 * B - B * (B - 1) / 2;  // first packed index
  V8 ra[6 - A] = {}, rb[6 - B] = {}, ga = {}, gb = {};
  for (std::size_t i = 8 * static_cast<std::size_t>(half); i < n; i += 16) {
    const V8 wv = load8(w + i), wrv = load8(wr + i);
    V8 j[6];
    for (int c = A; c < 6; ++c) j[c] = load8(J[c] + i);
    for (int c = A; c < 6; ++c) ra[c - A] += wv * j[A] * j[c];
    for (int c = B; c < 6; ++c) rb[c - B] += wv * j[B] * j[c];
    ga += wrv * j[A];
    gb += wrv * j[B];
  }
  for (int c = A; c < 6; ++c) std::memcpy(&acc[kA + c - A][8 * half], &ra[c - A], sizeof(V8));
  for (int c = B; c < 6; ++c) std::memcpy(&acc[kB + c - B][8 * half], &rb[c - B], sizeof(V8));
  std::memcpy(&acc[21 + A][8 * half], &ga, sizeof(V8));
  std::memcpy(&acc[21 + B][8 * half], &gb, sizeof(V8));
}

// ---- Blocked accumulation ------------------------------------------------------------------

/// accumulateNormalEquations with the weight kernel K. Lanes of 16 residuals are summed
/// separately (the loops over lanes vectorise); each block of 1024 residuals is summed in float
/// and added to the double accumulator. The weights of a block are formed first; then pairs of
/// rows of the normal matrix (0 and 5, 1 and 4, 2 and 3: nine sums each) are summed in
/// registers, one pass over the block's Jacobians per pair and half of the lanes.
template <class K>
void accumulateK(const float* r, const float* const* Jc, std::size_t n, float sigma, K kern, double term_weight,
                 NormalEquations& ne) {
  constexpr int L = 16;
  constexpr std::size_t kBlock = 1024;
  const float inv = 1.f / sigma;
  const float scale = static_cast<float>(term_weight) * inv * inv;
  alignas(64) float w[kBlock], wr[kBlock];
  for (std::size_t s = 0; s < n; s += kBlock) {
    const std::size_t end = std::min(n, s + kBlock);
    const std::size_t lanes_end = (end - s) / L * L;  // residuals in whole groups of L
    alignas(64) float acc[27][L];
    alignas(64) float cost[L] = {};
    const float* R = r + s;
    for (std::size_t i = 0; i < lanes_end; i += L) {
      for (int l = 0; l < L; ++l) {
        const float u = R[i + l] * inv;
        w[i + l] = kern.weight(u) * scale;
        wr[i + l] = w[i + l] * R[i + l];
        cost[l] += kern.rho(u);
      }
    }
    const float* J[6] = {Jc[0] + s, Jc[1] + s, Jc[2] + s, Jc[3] + s, Jc[4] + s, Jc[5] + s};
    for (int half = 0; half < 2; ++half) {
      accumulateRows<0, 5>(w, wr, J, lanes_end, half, acc);
      accumulateRows<1, 4>(w, wr, J, lanes_end, half, acc);
      accumulateRows<2, 3>(w, wr, J, lanes_end, half, acc);
    }
    float packed[27];
    double block_cost = 0;
    for (int k = 0; k < 27; ++k) {
      float t = 0;
      for (int l = 0; l < L; ++l) t += acc[k][l];
      packed[k] = t;
    }
    for (int l = 0; l < L; ++l) block_cost += cost[l];
    for (std::size_t i = s + lanes_end; i < end; ++i) {  // tail
      const float ri = r[i];
      const float u = ri * inv;
      const float wi = kern.weight(u) * scale;
      block_cost += kern.rho(u);
      const float Ji[6] = {Jc[0][i], Jc[1][i], Jc[2][i], Jc[3][i], Jc[4][i], Jc[5][i]};
      int k = 0;
      for (int a = 0; a < 6; ++a)
        for (int c = a; c < 6; ++c) packed[k++] += wi * Ji[a] * Ji[c];
      for (int a = 0; a < 6; ++a) packed[21 + a] += wi * ri * Ji[a];
    }
    ne.addPacked(packed, block_cost * term_weight, end - s);
  }
}

}  // namespace

void accumulateWeightedBlock(const float* w, const float* wr, const float* const* J, std::size_t n, float* packed) {
  constexpr int L = 16;
  const std::size_t lanes_end = n / L * L;
  alignas(64) float acc[27][L];
  for (int half = 0; half < 2; ++half) {
    accumulateRows<0, 5>(w, wr, J, lanes_end, half, acc);
    accumulateRows<1, 4>(w, wr, J, lanes_end, half, acc);
    accumulateRows<2, 3>(w, wr, J, lanes_end, half, acc);
  }
  for (int k = 0; k < 27; ++k) {
    float t = 0;
    for (int l = 0; l < L; ++l) t += acc[k][l];
    packed[k] += t;
  }
  for (std::size_t i = lanes_end; i < n; ++i) {  // tail
    const float Ji[6] = {J[0][i], J[1][i], J[2][i], J[3][i], J[4][i], J[5][i]};
    int k = 0;
    for (int a = 0; a < 6; ++a)
      for (int c = a; c < 6; ++c) packed[k++] += w[i] * Ji[a] * Ji[c];
    for (int a = 0; a < 6; ++a) packed[21 + a] += wr[i] * Ji[a];
  }
}

double robustCost(const float* r, std::size_t n, float sigma, const RobustWeight& weight, double term_weight) {
  const float inv = 1.f / sigma;
  return kernels::dispatch(weight, [&](auto kern) {
    constexpr int L = 16;
    alignas(64) float lanes[L] = {};
    std::size_t i = 0;
    for (; i + L <= n; i += L)
      for (int l = 0; l < L; ++l) lanes[l] += kern.rho(r[i + l] * inv);
    double c = 0;
    for (int l = 0; l < L; ++l) c += lanes[l];
    for (; i < n; ++i) c += kern.rho(r[i] * inv);
    return c * term_weight;
  });
}

void accumulateNormalEquations(const float* r, const float* const* J, std::size_t n, float sigma,
                               const RobustWeight& weight, double term_weight, NormalEquations& ne) {
  kernels::dispatch(weight, [&](auto kern) { accumulateK(r, J, n, sigma, kern, term_weight, ne); });
}

NormalEquations accumulateChunks(const ResidualBuffer& buf, const Chunks& chunks, const std::size_t* counts,
                                 float sigma, const RobustWeight& weight, double term_weight,
                                 std::vector<NormalEquations>& parts) {
  parts.assign(static_cast<std::size_t>(chunks.count), NormalEquations());
  chunks.run([&](int k) {
    const std::size_t b = chunks.begin[k];
    const float* J[6] = {buf.j[0].data() + b, buf.j[1].data() + b, buf.j[2].data() + b,
                         buf.j[3].data() + b, buf.j[4].data() + b, buf.j[5].data() + b};
    accumulateNormalEquations(buf.r.data() + b, J, counts[k], sigma, weight, term_weight, parts[k]);
  });
  NormalEquations total;
  for (int k = 0; k < chunks.count; ++k) total += parts[k];  // fixed order: deterministic
  total.symmetrize();
  return total;
}

}  // namespace densevo
