// The IRLS weights and the lane sums of the normal equations (accumulate_kernels.hpp), written once and compiled
// twice: by accumulate.cpp for the build's baseline (kernels::generic) and by
// accumulate_avx2.cpp with -mavx2 -mfma (kernels::avx2), with the 8-lane types of simd.hpp
// (same bits: multiplies and adds, no fusion). No include guard: the includer defines
// DENSEVO_ROWS_NAMESPACE first and has included accumulate_kernels.hpp and simd.hpp.
#ifndef DENSEVO_ROWS_NAMESPACE
#error "define DENSEVO_ROWS_NAMESPACE before including accumulate_rows.inc"
#endif

namespace densevo {
namespace kernels {
namespace DENSEVO_ROWS_NAMESPACE {
namespace {

using namespace simd::DENSEVO_SIMD_ISA;

// The loss kernels of robust.hpp, with internal linkage in this kernel set.
#include "densevo/robust/robust_losses.inc"

/// weighResiduals with the loss kernel K: 16 cost lanes, the loop over lanes vectorises.
template <class K>
void weighWith(K kern, const float* r, size_t n, float inv, float scale, float* w, float* wr, float* cost) {
  for (size_t i = 0; i < n; i += 16) {
    for (int l = 0; l < 16; ++l) {
      const float u = r[i + l] * inv;
      w[i + l] = kern.weight(u) * scale;
      wr[i + l] = w[i + l] * r[i + l];
      cost[l] += kern.rho(u);
    }
  }
}

/// Rows A and B of the 6x6 normal matrix (entries (A, c >= A), (B, c >= B)) and entries A and
/// B of the gradient, over the lanes [8 half, 8 half + 8) of every group of 16 residuals among
/// the first `n`: the sums of eight lanes stay in registers through the block (all 27 sums of
/// 16 lanes at once do not fit, and were added to memory for every residual). Each lane sums
/// the same products, in the same order, as one pass over all 27 would.
template <int A, int B>
void accumulateRowPair(const float* w, const float* wr, const float* const* J, size_t n, int half, float* acc) {
  static_assert(A < B, "rows in increasing order");
  constexpr int kA = 6 * A - A * (A - 1) / 2, kB = 6 * B - B * (B - 1) / 2;  // first packed index
  F8 ra[6 - A], rb[6 - B];
  for (F8& x : ra) x = set1(0.f);
  for (F8& x : rb) x = set1(0.f);
  F8 ga = set1(0.f), gb = set1(0.f);
  for (size_t i = 8 * static_cast<size_t>(half); i < n; i += 16) {
    const F8 wv = load8(w + i), wrv = load8(wr + i);
    F8 j[6];
    for (int c = A; c < 6; ++c) j[c] = load8(J[c] + i);
    const F8 wa = mul(wv, j[A]), wb = mul(wv, j[B]);
    for (int c = A; c < 6; ++c) ra[c - A] = add(ra[c - A], mul(wa, j[c]));
    for (int c = B; c < 6; ++c) rb[c - B] = add(rb[c - B], mul(wb, j[c]));
    ga = add(ga, mul(wrv, j[A]));
    gb = add(gb, mul(wrv, j[B]));
  }
  for (int c = A; c < 6; ++c) store8(acc + 16 * (kA + c - A) + 8 * half, ra[c - A]);
  for (int c = B; c < 6; ++c) store8(acc + 16 * (kB + c - B) + 8 * half, rb[c - B]);
  store8(acc + 16 * (21 + A) + 8 * half, ga);
  store8(acc + 16 * (21 + B) + 8 * half, gb);
}

/// The gain row (kGain: K = i1; 9 sums) or the offset row (K = 1; 8 sums) of the brightness
/// block over the lanes [8 half, 8 half + 8) of every group of 16 residuals, in registers
/// through the block as accumulateRowPair.
template <bool kGain>
void accumulateBrightnessRow(const float* w, const float* wr, const float* const* J, const float* i1, size_t n,
                             int half, float* acc) {
  constexpr int kFirst = kGain ? 0 : 9;
  constexpr int kSums = kGain ? 9 : 8;
  F8 s[kSums];
  for (F8& x : s) x = set1(0.f);
  for (size_t i = 8 * static_cast<size_t>(half); i < n; i += 16) {
    const F8 wv = load8(w + i), wrv = load8(wr + i);
    if (kGain) {
      const F8 iv = load8(i1 + i);
      const F8 wk = mul(wv, iv);
      for (int c = 0; c < 6; ++c) s[c] = add(s[c], mul(wk, load8(J[c] + i)));
      s[6] = add(s[6], mul(wk, iv));
      s[7] = add(s[7], wk);
      s[kSums - 1] = add(s[kSums - 1], mul(wrv, iv));
    } else {
      for (int c = 0; c < 6; ++c) s[c] = add(s[c], mul(wv, load8(J[c] + i)));
      s[6] = add(s[6], wv);
      s[kSums - 1] = add(s[kSums - 1], wrv);
    }
  }
  for (int k = 0; k < kSums; ++k) store8(acc + 16 * (kFirst + k) + 8 * half, s[k]);
}

}  // namespace

void accumulateBrightnessLanes(const float* w, const float* wr, const float* const* J, const float* i1, size_t n,
                               float* acc) {
  for (int half = 0; half < 2; ++half) {
    accumulateBrightnessRow<true>(w, wr, J, i1, n, half, acc);
    accumulateBrightnessRow<false>(w, wr, J, i1, n, half, acc);
  }
}

void accumulateLanes(const float* w, const float* wr, const float* const* J, size_t n, float* acc) {
  // Pairs of rows (0 and 5, 1 and 4, 2 and 3: nine sums each), one pass over the Jacobians per
  // pair and half of the lanes.
  for (int half = 0; half < 2; ++half) {
    accumulateRowPair<0, 5>(w, wr, J, n, half, acc);
    accumulateRowPair<1, 4>(w, wr, J, n, half, acc);
    accumulateRowPair<2, 3>(w, wr, J, n, half, acc);
  }
}

void weighResiduals(int type, float param, const float* r, size_t n, float inv, float scale, float* w, float* wr,
                    float* cost) {
  switch (type) {  // the order of WeightFunction (robust.hpp)
    case 0: return weighWith(L2{}, r, n, inv, scale, w, wr, cost);
    case 1: return weighWith(Huber{param}, r, n, inv, scale, w, wr, cost);
    case 2: return weighWith(Laplace{param}, r, n, inv, scale, w, wr, cost);
    case 3: return weighWith(Cauchy{param}, r, n, inv, scale, w, wr, cost);
    case 4: return weighWith(Tukey{param}, r, n, inv, scale, w, wr, cost);
    default: return weighWith(StudentT{param}, r, n, inv, scale, w, wr, cost);
  }
}

}  // namespace DENSEVO_ROWS_NAMESPACE
}  // namespace kernels
}  // namespace densevo
