/// @file accumulate.cpp
/// Robust cost and weighted normal equations of residual arrays (see accumulate.hpp).
#include "densevo/optim/accumulate.hpp"

#include "accumulate_kernels.hpp"
#include "densevo/simd/dispatch.hpp"
#include "densevo/simd/simd.hpp"

#include <algorithm>

#define DENSEVO_ROWS_NAMESPACE generic
#include "accumulate_rows.inc"
#undef DENSEVO_ROWS_NAMESPACE

namespace densevo {
namespace {

/// The lane sums of a block (accumulate_rows.inc; the generic set is that source compiled for
/// the build's baseline).
const simd::Kernel<kernels::AccumulateLanesFn> kAccumulateLanes{
    &kernels::generic::accumulateLanes, DENSEVO_AVX2_KERNEL(kernels::avx2::accumulateLanes)};
/// The lane sums of the brightness rows of a block (accumulate_rows.inc).
const simd::Kernel<kernels::AccumulateBrightnessLanesFn> kAccumulateBrightnessLanes{
    &kernels::generic::accumulateBrightnessLanes, DENSEVO_AVX2_KERNEL(kernels::avx2::accumulateBrightnessLanes)};
/// The weights and cost lanes of a block (accumulate_rows.inc).
const simd::Kernel<kernels::WeighResidualsFn> kWeighResiduals{
    &kernels::generic::weighResiduals, DENSEVO_AVX2_KERNEL(kernels::avx2::weighResiduals)};

static_assert(static_cast<int>(WeightFunction::L2) == 0 && static_cast<int>(WeightFunction::Huber) == 1 &&
                  static_cast<int>(WeightFunction::Laplace) == 2 && static_cast<int>(WeightFunction::Cauchy) == 3 &&
                  static_cast<int>(WeightFunction::Tukey) == 4 && static_cast<int>(WeightFunction::StudentT) == 5,
              "kernels::weighResiduals numbers the weight functions in this order");

// ---- Blocked accumulation ------------------------------------------------------------------

/// accumulateNormalEquations with the weight kernel K. Lanes of 16 residuals are summed
/// separately (the loops over lanes vectorise); each block of 1024 residuals is summed in float
/// and added to the double accumulator. The dispatched kernels form the weights of a block
/// and sum the lanes of the normal equations (accumulate_kernels.hpp); the loss kernel K
/// weighs the tail. With i1 (the reference intensities of the residuals), the brightness rows
/// too, from the same weights while the block is in cache.
template <class K>
void accumulateK(const float* r, const float* const* Jc, const float* i1, std::size_t n, float sigma, K kern,
                 const RobustWeight& weight, double term_weight, NormalEquations& ne) {
  constexpr int L = 16;
  constexpr std::size_t kBlock = 1024;
  const float inv = 1.f / sigma;
  const float scale = static_cast<float>(term_weight) * inv * inv;
  alignas(64) float w[kBlock], wr[kBlock];
  const kernels::AccumulateLanesFn lanes = kAccumulateLanes.get();
  const kernels::WeighResidualsFn weigh = kWeighResiduals.get();
  const kernels::AccumulateBrightnessLanesFn brightness_lanes = kAccumulateBrightnessLanes.get();
  const int type = static_cast<int>(weight.type);
  for (std::size_t s = 0; s < n; s += kBlock) {
    const std::size_t end = std::min(n, s + kBlock);
    const std::size_t lanes_end = (end - s) / L * L;  // residuals in whole groups of L
    alignas(64) float acc[27][L];
    alignas(64) float cost[L] = {};
    const float* R = r + s;
    weigh(type, weight.param, R, lanes_end, inv, scale, w, wr, cost);
    const float* J[6] = {Jc[0] + s, Jc[1] + s, Jc[2] + s, Jc[3] + s, Jc[4] + s, Jc[5] + s};
    lanes(w, wr, J, lanes_end, &acc[0][0]);
    float packed[27];
    double block_cost = 0;
    for (int k = 0; k < 27; ++k) {
      float t = 0;
      for (int l = 0; l < L; ++l) t += acc[k][l];
      packed[k] = t;
    }
    for (int l = 0; l < L; ++l) block_cost += cost[l];
    float packed_ab[17] = {};
    if (i1) {
      alignas(64) float acc_ab[17][L];
      brightness_lanes(w, wr, J, i1 + s, lanes_end, &acc_ab[0][0]);
      for (int k = 0; k < 17; ++k) {
        float t = 0;
        for (int l = 0; l < L; ++l) t += acc_ab[k][l];
        packed_ab[k] = t;
      }
    }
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
      if (i1) {
        const float ii = i1[i], wk = wi * ii, wri = wi * ri;
        for (int a = 0; a < 6; ++a) packed_ab[a] += wk * Ji[a];
        packed_ab[6] += wk * ii;
        packed_ab[7] += wk;
        packed_ab[8] += wri * ii;
        for (int a = 0; a < 6; ++a) packed_ab[9 + a] += wi * Ji[a];
        packed_ab[15] += wi;
        packed_ab[16] += wri;
      }
    }
    ne.addPacked(packed, block_cost * term_weight, end - s);
    if (i1) ne.addBrightnessPacked(packed_ab);
  }
}

}  // namespace

void accumulateWeightedBlock(const float* w, const float* wr, const float* const* J, std::size_t n, float* packed) {
  constexpr int L = 16;
  const std::size_t lanes_end = n / L * L;
  alignas(64) float acc[27][L];
  kAccumulateLanes.get()(w, wr, J, lanes_end, &acc[0][0]);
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

void accumulateWeightedBrightnessBlock(const float* w, const float* wr, const float* const* J, const float* i1,
                                       std::size_t n, float* packed_ab) {
  constexpr int L = 16;
  const std::size_t lanes_end = n / L * L;
  alignas(64) float acc[17][L];
  kAccumulateBrightnessLanes.get()(w, wr, J, i1, lanes_end, &acc[0][0]);
  for (int k = 0; k < 17; ++k) {
    float t = 0;
    for (int l = 0; l < L; ++l) t += acc[k][l];
    packed_ab[k] += t;
  }
  for (std::size_t i = lanes_end; i < n; ++i) {  // tail
    const float ii = i1[i], wk = w[i] * ii, wri = wr[i];
    for (int a = 0; a < 6; ++a) packed_ab[a] += wk * J[a][i];
    packed_ab[6] += wk * ii;
    packed_ab[7] += wk;
    packed_ab[8] += wri * ii;
    for (int a = 0; a < 6; ++a) packed_ab[9 + a] += w[i] * J[a][i];
    packed_ab[15] += w[i];
    packed_ab[16] += wri;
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
                               const RobustWeight& weight, double term_weight, NormalEquations& ne, const float* i1) {
  kernels::dispatch(weight, [&](auto kern) { accumulateK(r, J, i1, n, sigma, kern, weight, term_weight, ne); });
}

NormalEquations accumulateChunks(const ResidualBuffer& buf, const Chunks& chunks, const std::size_t* counts,
                                 float sigma, const RobustWeight& weight, double term_weight,
                                 std::vector<NormalEquations>& parts, bool brightness) {
  parts.assign(static_cast<std::size_t>(chunks.count), NormalEquations());
  chunks.run([&](int k) {
    const std::size_t b = chunks.begin[k];
    const float* J[6] = {buf.j[0].data() + b, buf.j[1].data() + b, buf.j[2].data() + b,
                         buf.j[3].data() + b, buf.j[4].data() + b, buf.j[5].data() + b};
    const float* i1 = brightness ? buf.i1.data() + b : nullptr;
    accumulateNormalEquations(buf.r.data() + b, J, counts[k], sigma, weight, term_weight, parts[k], i1);
  });
  NormalEquations total;
  for (int k = 0; k < chunks.count; ++k) total += parts[k];  // fixed order: deterministic
  total.symmetrize();
  return total;
}

}  // namespace densevo
