/// @file accumulate.hpp
/// The passes of one linearisation over a term's residuals: the robust cost and the weighted
/// normal equations, on raw arrays, and over the chunks of a level in parallel.
///
/// A level's reference points are split into a fixed number of chunks (Chunks); chunk k of a
/// term writes its valid residuals to [begin[k], begin[k] + count[k]) of the term's buffer,
/// leaving gaps instead of compacting, and every pass runs over those segments. Sums are formed
/// per chunk and added in chunk order, so results are bit-identical for any thread count.
#pragma once

#include "densevo/optim/normal_equations.hpp"
#include "densevo/optim/residuals.hpp"
#include "densevo/parallel/thread_pool.hpp"
#include "densevo/robust/robust.hpp"

#include <cstddef>
#include <vector>

namespace densevo {

/// The fixed split of a level's n reference points into chunks, and the threads that run them.
struct Chunks {
  /// Fixed number of chunks whatever the thread count (see the file comment). More chunks than
  /// threads: on a shared machine a thread that is descheduled holds up only its current chunk.
  static constexpr int kChunks = 32;
  /// Levels with fewer points run serially (waking the workers would cost more than the pass).
  static constexpr std::size_t kMinParallelPoints = 1024;

  int count = kChunks;
  int threads = 1;
  std::size_t points = 0;
  std::vector<std::size_t> begin = std::vector<std::size_t>(kChunks), end = std::vector<std::size_t>(kChunks);

  /// Chunk k covers points [n k / count, n (k + 1) / count).
  void split(std::size_t n) {
    points = n;
    for (int k = 0; k < count; ++k) {
      begin[k] = n * static_cast<std::size_t>(k) / count;
      end[k] = n * static_cast<std::size_t>(k + 1) / count;
    }
  }
  /// Runs f(k) for every chunk, in parallel unless the level is small.
  template <class F>
  void run(F&& f) const {
    parallelFor(points < kMinParallelPoints ? 1 : threads, count, f);
  }
};

/// Robust cost sum_i rho(r_i / sigma) of r[0..n), times term_weight: 16 float lanes, then double.
double robustCost(const float* r, std::size_t n, float sigma, const RobustWeight& weight, double term_weight);

/// Adds to `ne` the weighted normal equations of r[0..n) with Jacobian columns J[0..5][0..n):
/// H += sum_i w_i J_i^T J_i, b += sum_i w_i r_i J_i^T, cost += sum_i rho(u_i) term_weight,
/// count += n, with u_i = r_i / sigma and w_i = weight(u_i) term_weight / sigma^2. Only the
/// upper triangle of H is formed (see NormalEquations::symmetrize). Blocks of 1024 residuals
/// are summed in float in 16 lanes, each block then added in double. With i1 (the reference
/// intensities I1 of the residuals), also the brightness block of the affine model
/// (NormalEquations::H_pa, H_aa, b_a, with K_i = (I1_i, 1)) from the same weights, in the same
/// blocks.
void accumulateNormalEquations(const float* r, const float* const* J, std::size_t n, float sigma,
                               const RobustWeight& weight, double term_weight, NormalEquations& ne,
                               const float* i1 = nullptr);

/// Adds to packed[0..27) (the 21 upper-triangle entries of H, row-major, then the 6 of b) the
/// sums w_i J_i^T J_i and wr_i J_i^T over i < n, with explicit weights w and weighted residuals
/// wr (as the blocks of accumulateNormalEquations: 16 float lanes; meant for n <= 1024).
void accumulateWeightedBlock(const float* w, const float* wr, const float* const* J, std::size_t n, float* packed);
/// The brightness rows of such a block (normal_equations.hpp) with K_i = (i1[i], 1), added to
/// packed_ab[0..16] in the order of NormalEquations::addBrightnessPacked.
void accumulateWeightedBrightnessBlock(const float* w, const float* wr, const float* const* J, const float* i1,
                                       std::size_t n, float* packed_ab);

/// The normal equations of one term over its chunk segments (counts[k] residuals from
/// chunks.begin[k]), the chunks in parallel and their sums added in chunk order; symmetric.
/// `parts` is working memory (one entry per chunk). With `brightness`, the brightness block
/// too, from buf.i1.
NormalEquations accumulateChunks(const ResidualBuffer& buf, const Chunks& chunks, const std::size_t* counts,
                                 float sigma, const RobustWeight& weight, double term_weight,
                                 std::vector<NormalEquations>& parts, bool brightness = false);

}  // namespace densevo
