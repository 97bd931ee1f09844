#include "densevo/optim/align.hpp"

#include "densevo/robust/robust.hpp"
#include "densevo/parallel/thread_pool.hpp"

#if defined(__AVX2__)
#include <immintrin.h>
#endif
#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>

#include <algorithm>
#include <array>
#include <cstring>
#include <functional>
#include <limits>
#include <memory>
#include <cmath>
#include <stdexcept>
#include <string>


namespace densevo {

using Matrix6d = Eigen::Matrix<double, 6, 6>;
using Vector6d = Eigen::Matrix<double, 6, 1>;

const char* toString(Solver s) {
  switch (s) {
    case Solver::GaussNewton: return "gn";
    case Solver::LevenbergMarquardt: return "lm";
  }
  return "?";
}

Solver parseSolver(const std::string& s) {
  if (s == "gn" || s == "gauss_newton" || s == "gauss-newton") return Solver::GaussNewton;
  if (s == "lm" || s == "levenberg_marquardt" || s == "levenberg-marquardt") return Solver::LevenbergMarquardt;
  throw std::invalid_argument("solver: expected 'gn' or 'lm', got '" + s + "'");
}

const char* toString(AlignStatus s) {
  switch (s) {
    case AlignStatus::Converged: return "converged";
    case AlignStatus::MaxIterations: return "max_iterations";
    case AlignStatus::TooFewResiduals: return "too_few_residuals";
    case AlignStatus::Degenerate: return "degenerate";
    case AlignStatus::Diverged: return "diverged";
    case AlignStatus::NonFiniteStep: return "non_finite_step";
    case AlignStatus::Inconsistent: return "inconsistent";
  }
  return "?";
}

namespace {

[[noreturn]] void bad(const std::string& what) { throw std::invalid_argument(what); }

bool finitePositive(double v) { return std::isfinite(v) && v > 0; }

}  // namespace

void AlignOptions::validate() const {
  if (levels < 1 || levels > 12) bad("levels: expected 1..12, got " + std::to_string(levels));
  if (finest_level < 0 || finest_level >= levels)
    bad("finest_level: expected 0..levels-1 (" + std::to_string(levels - 1) + "), got " + std::to_string(finest_level));
  if (threads < 1 || threads > 256) bad("threads: expected 1..256, got " + std::to_string(threads));
  if (max_iterations < 1 || max_iterations > 10000) bad("max_iterations: expected 1..10000, got " + std::to_string(max_iterations));
  for (std::size_t i = 0; i < max_iterations_per_level.size(); ++i)
    if (max_iterations_per_level[i] < 0 || max_iterations_per_level[i] > 10000)
      bad("max_iterations_per_level[" + std::to_string(i) + "]: expected 0..10000, got " +
          std::to_string(max_iterations_per_level[i]));
  // 0 skips the iterations of a coarse level; at the finest level it would return the initial
  // guess as if it were an estimate.
  if (iterationsAt(finest_level) < 1)
    bad("max_iterations_per_level[" + std::to_string(finest_level) +
        "]: the finest level used (finest_level) needs at least 1 iteration, got 0");
  if (!(step_tolerance >= 0) || !std::isfinite(step_tolerance)) bad("step_tolerance: expected a finite value >= 0");
  if (!(cost_tolerance >= 0) || !std::isfinite(cost_tolerance)) bad("cost_tolerance: expected a finite value >= 0");
  if (!(step_pixel_tolerance >= 0) || !std::isfinite(step_pixel_tolerance))
    bad("step_pixel_tolerance: expected a finite value >= 0");
  if (!finitePositive(lm_initial_lambda)) bad("lm_initial_lambda: expected a finite value > 0");
  if (!(lm_lambda_up > 1) || !std::isfinite(lm_lambda_up)) bad("lm_lambda_up: expected a finite value > 1");
  if (!(lm_lambda_down > 0 && lm_lambda_down < 1)) bad("lm_lambda_down: expected a value in (0, 1)");
  if (!(lm_max_lambda > lm_initial_lambda) || !std::isfinite(lm_max_lambda)) bad("lm_max_lambda: expected a finite value > lm_initial_lambda");
  weight.validate();
  depth_weight.validate();
  if (!(min_gradient >= 0) || !std::isfinite(min_gradient)) bad("min_gradient: expected a finite value >= 0");
  if (!(geometric_weight >= 0) || !std::isfinite(geometric_weight)) bad("geometric_weight: expected a finite value >= 0");
  if (!prior_information.allFinite()) bad("prior_information: expected finite values");
  if (!(prior_information - prior_information.transpose()).isZero(1e-9 * (1 + prior_information.norm())))
    bad("prior_information: expected a symmetric matrix");
  if (prior_information.selfadjointView<Eigen::Lower>().eigenvalues().minCoeff() < -1e-9 * (1 + prior_information.norm()))
    bad("prior_information: expected a positive semi-definite matrix");
  if (min_residuals < 6) bad("min_residuals: expected >= 6, got " + std::to_string(min_residuals));
  if (!(min_valid_ratio >= 0 && min_valid_ratio <= 1)) bad("min_valid_ratio: expected a value in [0, 1]");
  if (!(inlier_threshold > 0) || !std::isfinite(inlier_threshold)) bad("inlier_threshold: expected a finite value > 0");
  if (!(min_inlier_ratio >= 0 && min_inlier_ratio <= 1)) bad("min_inlier_ratio: expected a value in [0, 1]");
  if (!finitePositive(max_translation)) bad("max_translation: expected a finite value > 0");
  if (!finitePositive(max_rotation)) bad("max_rotation: expected a finite value > 0");
  if (!(degenerate_threshold >= 0 && degenerate_threshold < 1)) bad("degenerate_threshold: expected a value in [0, 1)");
  if (covariance_window < 0 || covariance_window > 8) bad("covariance_window: expected 0..8, got " + std::to_string(covariance_window));
  auto checkScale = [](const ScaleOptions& s, const char* name) {
    if (!(s.fixed_sigma > 0) || !std::isfinite(s.fixed_sigma)) bad(std::string(name) + ".fixed_sigma: expected a finite value > 0");
    if (!(s.nu > 0) || !std::isfinite(s.nu)) bad(std::string(name) + ".nu: expected a finite value > 0");
    if (s.max_iterations < 1) bad(std::string(name) + ".max_iterations: expected >= 1");
  };
  checkScale(scale, "scale");
  checkScale(depth_scale, "depth_scale");
}

// ---------------------------------------------------------------------------------------------

namespace {

/// Scores of [b, e) into 8-float slots: slot s = (slot_of ? slot_of[i] : i) of residual i gets
/// (wr[i] J_0[i], ..., wr[i] J_5[i], 0, 0), and index[v_p w + u_p] = s for its point p =
/// point[i]. Returns the first i not done: with AVX2, eight residuals at a time are multiplied
/// as six 8-wide rows and transposed into eight slots (each one 32-byte store); the caller does
/// the rest. The products are the same single multiplications as one at a time, so the slots
/// are bit-identical either way.
std::size_t scatterScores8(const float* __restrict wr, const float* __restrict const* J,
                           const std::int32_t* __restrict point, const std::int32_t* __restrict slot_of,
                           const std::int32_t* __restrict pu, const std::int32_t* __restrict pv, int w,
                           float* __restrict field, std::int32_t* __restrict index, std::size_t b, std::size_t e) {
  std::size_t i = b;
#if defined(__AVX2__)
  const __m256 zero = _mm256_setzero_ps();
  for (; i + 8 <= e; i += 8) {
    const __m256 wv = _mm256_loadu_ps(wr + i);
    const __m256 a0 = _mm256_mul_ps(wv, _mm256_loadu_ps(J[0] + i));
    const __m256 a1 = _mm256_mul_ps(wv, _mm256_loadu_ps(J[1] + i));
    const __m256 a2 = _mm256_mul_ps(wv, _mm256_loadu_ps(J[2] + i));
    const __m256 a3 = _mm256_mul_ps(wv, _mm256_loadu_ps(J[3] + i));
    const __m256 a4 = _mm256_mul_ps(wv, _mm256_loadu_ps(J[4] + i));
    const __m256 a5 = _mm256_mul_ps(wv, _mm256_loadu_ps(J[5] + i));
    // 8x8 transpose (rows a0..a5 and two zero rows -> one column per residual): interleave
    // pairs of rows, then pairs of pairs, then the 128-bit halves.
    const __m256 t0 = _mm256_unpacklo_ps(a0, a1), t1 = _mm256_unpackhi_ps(a0, a1);
    const __m256 t2 = _mm256_unpacklo_ps(a2, a3), t3 = _mm256_unpackhi_ps(a2, a3);
    const __m256 t4 = _mm256_unpacklo_ps(a4, a5), t5 = _mm256_unpackhi_ps(a4, a5);
    const __m256 u0 = _mm256_shuffle_ps(t0, t2, 0x44), u1 = _mm256_shuffle_ps(t0, t2, 0xEE);
    const __m256 u2 = _mm256_shuffle_ps(t1, t3, 0x44), u3 = _mm256_shuffle_ps(t1, t3, 0xEE);
    const __m256 u4 = _mm256_shuffle_ps(t4, zero, 0x44), u5 = _mm256_shuffle_ps(t4, zero, 0xEE);
    const __m256 u6 = _mm256_shuffle_ps(t5, zero, 0x44), u7 = _mm256_shuffle_ps(t5, zero, 0xEE);
    __m256 col[8];
    col[0] = _mm256_permute2f128_ps(u0, u4, 0x20);
    col[1] = _mm256_permute2f128_ps(u1, u5, 0x20);
    col[2] = _mm256_permute2f128_ps(u2, u6, 0x20);
    col[3] = _mm256_permute2f128_ps(u3, u7, 0x20);
    col[4] = _mm256_permute2f128_ps(u0, u4, 0x31);
    col[5] = _mm256_permute2f128_ps(u1, u5, 0x31);
    col[6] = _mm256_permute2f128_ps(u2, u6, 0x31);
    col[7] = _mm256_permute2f128_ps(u3, u7, 0x31);
    for (int k = 0; k < 8; ++k) {
      const std::int32_t p = point[i + k];
      const std::size_t slot = slot_of ? static_cast<std::size_t>(slot_of[i + k]) : i + k;
      _mm256_storeu_ps(field + 8 * slot, col[k]);
      index[static_cast<std::size_t>(pv[p]) * w + pu[p]] = static_cast<std::int32_t>(slot);
    }
  }
#else
  (void)wr, (void)J, (void)point, (void)slot_of, (void)pu, (void)pv, (void)w, (void)field, (void)index, (void)e;
#endif
  return i;
}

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

/// Buffers of one alignment, sized for the largest level seen. Kept between alignments on the
/// same thread (see Lease): at 640x480 they hold several MB, and allocating them afresh for
/// every frame costs page faults comparable to a whole level's evaluation.
struct Workspace {
  ResidualBuffer pbuf, dbuf;
  std::vector<float> scratch, gathered;
  std::vector<float> score_field;         // covariance: per-point score, 8 per point (6 + padding)
  std::vector<float> weighted;            // covariance: w_i r_i / sigma^2 per residual
  std::vector<std::int32_t> pixel_index;  // covariance: pixel -> point with a score
};

/// Takes a Workspace from the calling thread's free list (or makes one) and returns it there
/// when destroyed; concurrent Aligners each hold their own. At most two are kept per thread.
class WorkspaceLease {
 public:
  WorkspaceLease() {
    auto& pool = freeList();
    if (pool.empty()) {
      ws_ = std::make_unique<Workspace>();
    } else {
      ws_ = std::move(pool.back());
      pool.pop_back();
    }
  }
  ~WorkspaceLease() {
    auto& pool = freeList();
    if (pool.size() < 2) pool.push_back(std::move(ws_));
  }
  WorkspaceLease(const WorkspaceLease&) = delete;
  WorkspaceLease& operator=(const WorkspaceLease&) = delete;
  Workspace& get() { return *ws_; }

 private:
  static std::vector<std::unique_ptr<Workspace>>& freeList() {
    thread_local std::vector<std::unique_ptr<Workspace>> pool;
    return pool;
  }
  std::unique_ptr<Workspace> ws_;
};

}  // namespace

struct Aligner::Impl {
  const RgbdFrame& ref;
  const RgbdFrame& cur;
  AlignOptions opt;
  bool use_depth;
  PhotometricResidual photo_term;
  DepthResidual depth_term;
  // Chunk k of a level's reference points, [chunk_begin[k], chunk_end[k]), writes its valid
  // residuals to [chunk_begin[k], chunk_begin[k] + chunk_np[k]) of pbuf (chunk_nd: dbuf): the
  // buffers keep those gaps instead of being compacted, and every later pass runs over the
  // chunks' segments, in parallel.
  WorkspaceLease lease;
  ResidualBuffer& pbuf = lease.get().pbuf;
  ResidualBuffer& dbuf = lease.get().dbuf;
  std::vector<std::size_t> chunk_begin, chunk_end, chunk_np, chunk_nd;
  std::vector<double> chunk_cost, chunk_dcost;  // trial cost per chunk (fused into evaluate)
  std::vector<double> chunk_sum;                 // per-chunk partial sums of scalar passes
  // The first pass of the Student-t scale iteration at the frozen scales, per chunk, fused
  // into evaluate (the iteration of the next linearisation starts at those scales), and the
  // 1/sigma it was formed with (0: none).
  std::vector<double> chunk_tsum, chunk_dtsum;
  float fused_inv = 0.f, fused_dinv = 0.f;
  std::vector<NormalEquations> parts;  // per-chunk partial sums of pass 2
  std::vector<float>& scratch = lease.get().scratch;
  std::vector<float>& gathered = lease.get().gathered;
  std::vector<float>& score_field = lease.get().score_field;
  std::vector<float>& weighted = lease.get().weighted;
  std::vector<std::int32_t>& pixel_index = lease.get().pixel_index;
  LevelContext ctx;
  int level = -1;
  /// A step taken after the last evaluate without evaluating it (step_pixel_tolerance): the
  /// buffers hold the residuals before it, and the covariance uses their linear prediction
  /// after it, r + J delta, so that the scores are those at the final estimate.
  float pending[6] = {0, 0, 0, 0, 0, 0};
  /// Fixed number of chunks whatever the thread count: sums are formed chunk by chunk in a
  /// fixed order, so results are bit-identical for any number of threads. More chunks than
  /// threads (each thread takes its own share first, then helps with the rest, see
  /// ThreadPool): on a shared machine a thread that is descheduled holds up only its current
  /// chunk.
  static constexpr int kChunks = 32;
  /// Depth residual scale (m) below which the depth term carries no information (far below
  /// the millimetre noise of RGB-D depth): see linearizeCurrent.
  static constexpr float kMinInformativeDepthSigma = 1e-4f;
  int chunks = kChunks;

  Impl(const RgbdFrame& r, const RgbdFrame& c, const AlignOptions& o)
      : ref(r), cur(c), opt(o), use_depth(o.geometric_weight > 0) {
    opt.validate();
    if (r.width() != c.width() || r.height() != c.height())
      bad("current: frame size " + std::to_string(c.width()) + "x" + std::to_string(c.height()) +
          " differs from the reference frame's " + std::to_string(r.width()) + "x" + std::to_string(r.height()));
    if (opt.levels > r.maxLevels())
      bad("levels: a " + std::to_string(r.width()) + "x" + std::to_string(r.height()) + " frame allows at most " +
          std::to_string(r.maxLevels()) + ", got " + std::to_string(opt.levels));
    // The Student-t scale and weight describe one distribution: use the weight's nu.
    if (opt.weight.type == WeightFunction::StudentT) opt.scale.nu = opt.weight.param;
    if (opt.depth_weight.type == WeightFunction::StudentT) opt.depth_scale.nu = opt.depth_weight.param;
    chunk_begin.resize(chunks);
    chunk_end.resize(chunks);
    chunk_np.assign(chunks, 0);
    chunk_nd.assign(chunks, 0);
    chunk_cost.assign(chunks, 0.0);
    chunk_dcost.assign(chunks, 0.0);
    chunk_sum.assign(chunks, 0.0);
    chunk_tsum.assign(chunks, 0.0);
    chunk_dtsum.assign(chunks, 0.0);
    parts.resize(chunks);
  }

  /// Pixel selection of level l. Box-filter downsampling halves the noise of the intensity
  /// gradient at every level while edges keep their gradient, so the threshold, set against the
  /// noise at full resolution, is halved per level: the same share of noise-only pixels is
  /// selected everywhere, and coarse levels keep the weak gradients that widen the basin of
  /// convergence.
  SelectionParams selection(int l) const { return {std::ldexp(opt.min_gradient, -l), use_depth}; }

  void setLevel(int l) {
    level = l;
    const PinholeCamera cam = ref.levelCamera(l);
    ctx.ref = &ref.referencePoints(l, selection(l));
    ctx.cur_intensity = &cur.intensityGradient(l);
    ctx.cur_depth = use_depth ? &cur.depthGradient(l) : nullptr;
    ctx.fx = static_cast<float>(cam.fx());
    ctx.fy = static_cast<float>(cam.fy());
    ctx.cx = static_cast<float>(cam.cx());
    ctx.cy = static_cast<float>(cam.cy());
    ctx.min_depth = std::max(cur.options().min_depth, 1e-3f);
    const std::size_t n = ctx.ref->size();
    pbuf.reserve(n);
    if (use_depth) dbuf.reserve(n);
    for (int k = 0; k < chunks; ++k) {
      chunk_begin[k] = n * static_cast<std::size_t>(k) / chunks;
      chunk_end[k] = n * static_cast<std::size_t>(k + 1) / chunks;
    }
  }

  /// Runs f(k) for every chunk; levels with few points run serially (waking the workers
  /// would cost more than the pass).
  template <class F>
  void parallelChunks(F&& f) {
    const bool small = ctx.ref == nullptr || ctx.ref->size() < 1024;
    parallelFor(small ? 1 : opt.threads, chunks, f);
  }

  const std::vector<std::size_t>& counts(const ResidualBuffer& buf) const {
    return &buf == &pbuf ? chunk_np : chunk_nd;
  }

  /// Pass 1: residuals and Jacobians of every term at T into the chunks' segments. With
  /// sigma > 0 the robust cost of each chunk at that (frozen) scale is formed in the same pass,
  /// while the chunk's residuals are still in cache.
  void evaluate(const SE3d& T, float sigma = -1.f, float depth_sigma = -1.f) {
    const Eigen::Matrix3f R = T.rotationMatrix().cast<float>();
    const Eigen::Vector3f t = T.translation().cast<float>();
    std::fill(std::begin(pending), std::end(pending), 0.f);
    fused_inv = sigma > 0 ? firstScaleInv(sigma, opt.scale) : 0.f;
    fused_dinv = depth_sigma > 0 ? firstScaleInv(depth_sigma, opt.depth_scale) : 0.f;
    parallelChunks([&](int k) {
      const std::size_t b = chunk_begin[k];
      chunk_np[k] = photo_term.evaluate(ctx, R, t, b, chunk_end[k], pbuf, b);
      if (sigma > 0) chunk_cost[k] = robustCost(pbuf, b, b + chunk_np[k], sigma, opt.weight, 1.0);
      if (fused_inv > 0) chunk_tsum[k] = studentTScalePass(pbuf.r.data() + b, chunk_np[k], fused_inv, opt.scale.nu);
      if (use_depth) {
        chunk_nd[k] = depth_term.evaluate(ctx, R, t, b, chunk_end[k], dbuf, b);
        if (depth_sigma > 0)
          chunk_dcost[k] = robustCost(dbuf, b, b + chunk_nd[k], depth_sigma, opt.depth_weight, opt.geometric_weight);
        if (fused_dinv > 0)
          chunk_dtsum[k] = studentTScalePass(dbuf.r.data() + b, chunk_nd[k], fused_dinv, opt.depth_scale.nu);
      }
    });
    pbuf.count = 0;
    dbuf.count = 0;
    for (int k = 0; k < chunks; ++k) {
      pbuf.count += chunk_np[k];
      if (use_depth) dbuf.count += chunk_nd[k];
    }
  }

  /// The 1/sigma of the first pass of iterateStudentTScale started at `sigma` (0 when the
  /// estimator is not the t iteration).
  static float firstScaleInv(float sigma, const ScaleOptions& so) {
    if (so.type != ScaleEstimator::StudentT) return 0.f;
    return static_cast<float>(1.0 / std::max(static_cast<double>(sigma), static_cast<double>(so.min_sigma)));
  }

  /// The residual values of all segments, contiguous (for the start of the scale iteration
  /// and the MAD estimate, which need order statistics).
  const float* gatherResiduals(const ResidualBuffer& buf) {
    const auto& cnt = counts(buf);
    gathered.resize(buf.count);
    std::size_t n = 0;
    for (int k = 0; k < chunks; ++k) {
      std::copy_n(buf.r.data() + chunk_begin[k], cnt[k], gathered.data() + n);
      n += cnt[k];
    }
    return gathered.data();
  }

  float estimateSigma(const ResidualBuffer& buf, const ScaleOptions& so, float initial) {
    if (so.type != ScaleEstimator::StudentT || buf.count == 0)
      return std::max(estimateScale(buf.count ? gatherResiduals(buf) : nullptr, buf.count, so, scratch, initial),
                      so.min_sigma);
    const double start = (std::isfinite(initial) && initial > 0.f)
                             ? static_cast<double>(initial)
                             : studentTScaleStart(gatherResiduals(buf), buf.count, scratch);
    const auto& cnt = counts(buf);
    // The pass at the starting scale was formed by evaluate when it was given that scale.
    float& fused = &buf == &pbuf ? fused_inv : fused_dinv;
    const std::vector<double>& fused_sum = &buf == &pbuf ? chunk_tsum : chunk_dtsum;
    const float sigma = iterateStudentTScale(buf.count, start, so, [&](float inv_sigma) {
      const bool reuse = fused > 0 && inv_sigma == fused;
      fused = 0.f;
      if (!reuse) {
        parallelChunks([&](int k) {
          chunk_sum[k] = studentTScalePass(buf.r.data() + chunk_begin[k], cnt[k], inv_sigma, so.nu);
        });
      }
      const std::vector<double>& sums = reuse ? fused_sum : chunk_sum;
      double total = 0;
      for (int k = 0; k < chunks; ++k) total += sums[k];
      return total;
    });
    return std::max(sigma, so.min_sigma);
  }

  /// Eight lanes of float (GCC/Clang vectors; one AVX register).
  typedef float V8 __attribute__((vector_size(8 * sizeof(float))));

  static V8 load8(const float* p) {
    V8 v;
    std::memcpy(&v, p, sizeof(v));
    return v;
  }

  /// Rows A and B of the 6x6 normal matrix (entries (A, c >= A), (B, c >= B)) and entries A and
  /// B of the gradient, over the lanes [8 half, 8 half + 8) of every group of 16 residuals among
  /// the first `n` of a block: the sums of eight lanes stay in registers through the block
  /// (all 27 sums of 16 lanes at once do not fit, and were added to memory for every residual).
  /// Each lane sums the same products, in the same order, as one pass over all 27 would.
  template <int A, int B>
  static void accumulateRows(const float* w, const float* wr, const float* const* J, std::size_t n, int half,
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

  /// Pass 2 over [b, e): weighted normal equations of one term. Lanes of 16 residuals are
  /// summed separately (the loops over lanes vectorise); each block of 1024 residuals is summed
  /// in float and added to the double accumulator. The weights of a block are formed first;
  /// then pairs of rows of the normal matrix (0 and 5, 1 and 4, 2 and 3: nine sums each) are
  /// summed in registers, one pass over the block's Jacobians per pair and half of the lanes.
  template <class K>
  static void accumulateRangeK(const ResidualBuffer& buf, std::size_t b, std::size_t e, float sigma, K kern,
                               double term_weight, NormalEquations& ne) {
    constexpr int L = 16;
    constexpr std::size_t kBlock = 1024;
    const float inv = 1.f / sigma;
    const float scale = static_cast<float>(term_weight) * inv * inv;
    alignas(64) float w[kBlock], wr[kBlock];
    for (std::size_t s = b; s < e; s += kBlock) {
      const std::size_t end = std::min(e, s + kBlock);
      const std::size_t lanes_end = (end - s) / L * L;  // residuals in whole groups of L
      alignas(64) float acc[27][L];
      alignas(64) float cost[L] = {};
      const float* R = buf.r.data() + s;
      for (std::size_t i = 0; i < lanes_end; i += L) {
        for (int l = 0; l < L; ++l) {
          const float u = R[i + l] * inv;
          w[i + l] = kern.weight(u) * scale;
          wr[i + l] = w[i + l] * R[i + l];
          cost[l] += kern.rho(u);
        }
      }
      const float* J[6] = {buf.j[0].data() + s, buf.j[1].data() + s, buf.j[2].data() + s,
                           buf.j[3].data() + s, buf.j[4].data() + s, buf.j[5].data() + s};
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
        const float r = buf.r[i];
        const float u = r * inv;
        const float wi = kern.weight(u) * scale;
        block_cost += kern.rho(u);
        const float Ji[6] = {buf.j[0][i], buf.j[1][i], buf.j[2][i], buf.j[3][i], buf.j[4][i], buf.j[5][i]};
        int k = 0;
        for (int a = 0; a < 6; ++a)
          for (int c = a; c < 6; ++c) packed[k++] += wi * Ji[a] * Ji[c];
        for (int a = 0; a < 6; ++a) packed[21 + a] += wi * r * Ji[a];
      }
      ne.addPacked(packed, block_cost * term_weight, end - s);
    }
  }

  static void accumulateRange(const ResidualBuffer& buf, std::size_t b, std::size_t e, float sigma,
                              const RobustWeight& wf, double term_weight, NormalEquations& ne) {
    kernels::dispatch(wf, [&](auto kern) { accumulateRangeK(buf, b, e, sigma, kern, term_weight, ne); });
  }

  NormalEquations accumulate(const ResidualBuffer& buf, float sigma, const RobustWeight& wf, double term_weight) {
    const auto& cnt = counts(buf);
    for (auto& p : parts) p = NormalEquations();
    parallelChunks([&](int k) {
      accumulateRange(buf, chunk_begin[k], chunk_begin[k] + cnt[k], sigma, wf, term_weight, parts[k]);
    });
    NormalEquations total;
    for (int k = 0; k < chunks; ++k) total += parts[k];  // fixed order: deterministic
    total.symmetrize();
    return total;
  }

  /// Robust cost sum_i rho(r_i / sigma) of buf over [b, e), times term_weight.
  static double robustCost(const ResidualBuffer& buf, std::size_t b, std::size_t e, float sigma,
                           const RobustWeight& wf, double term_weight) {
    const float inv = 1.f / sigma;
    const float* r = buf.r.data();
    return kernels::dispatch(wf, [&](auto kern) {
      constexpr int L = 16;
      alignas(64) float lanes[L] = {};
      std::size_t i = b;
      for (; i + L <= e; i += L)
        for (int l = 0; l < L; ++l) lanes[l] += kern.rho(r[i + l] * inv);
      double c = 0;
      for (int l = 0; l < L; ++l) c += lanes[l];
      for (; i < e; ++i) c += kern.rho(r[i] * inv);
      return c * term_weight;
    });
  }

  /// Data cost of the last evaluate (which must have been given the frozen scales), normalised
  /// to `n_ref` residuals so that points leaving the image do not look like a cost decrease.
  double dataCost(std::size_t n_ref, std::size_t nd_ref) const {
    double c = 0, cd = 0;
    for (int k = 0; k < chunks; ++k) {
      c += chunk_cost[k];
      cd += chunk_dcost[k];
    }
    double total = pbuf.count ? c * static_cast<double>(n_ref) / static_cast<double>(pbuf.count) : 0.0;
    if (use_depth && dbuf.count) total += cd * static_cast<double>(nd_ref) / static_cast<double>(dbuf.count);
    return total;
  }

  NormalEquations linearizeCurrent(float& sigma, float& depth_sigma) {
    sigma = estimateSigma(pbuf, opt.scale, sigma);
    NormalEquations ne = accumulate(pbuf, sigma, opt.weight, 1.0);
    if (use_depth && dbuf.count >= 6) {
      depth_sigma = estimateSigma(dbuf, opt.depth_scale, depth_sigma);
      if (depth_sigma < kMinInformativeDepthSigma) {
        // Depth residuals (nearly) all exactly zero: the two depth maps are one measurement
        // (a depth image associated with two colour images, as in TUM lists made by nearest
        // timestamp). They say nothing about the motion, and their collapsed scale would weight
        // them without bound: the geometric term is dropped for the rest of this alignment.
        use_depth = false;
        dbuf.count = 0;
        std::fill(chunk_nd.begin(), chunk_nd.end(), 0);
        std::fill(chunk_dcost.begin(), chunk_dcost.end(), 0.0);
      } else {
        ne += accumulate(dbuf, depth_sigma, opt.depth_weight, opt.geometric_weight);
      }
    }
    return ne;
  }

  /// Largest image displacement, in pixels of the current level, that the right increment
  /// delta applied at T causes on an evenly spaced sample of the reference points, to first
  /// order: dp = R (v + w x P), d(u, v) = f (dp_xy / p_z - p_xy dp_z / p_z^2).
  double stepPixels(const SE3d& T, const Vector6d& delta) const {
    constexpr std::size_t kSamples = 64;
    const ReferencePoints& pts = *ctx.ref;
    const std::size_t n = pts.size();
    if (n == 0) return 0.0;
    const std::size_t stride = std::max<std::size_t>(1, n / kSamples);
    const Eigen::Matrix3d R = T.rotationMatrix();
    const Eigen::Vector3d t = T.translation();
    const Eigen::Vector3d v = delta.head<3>(), w = delta.tail<3>();
    double worst = 0.0;
    for (std::size_t i = stride / 2; i < n; i += stride) {
      const Eigen::Vector3d P(pts.x[i], pts.y[i], pts.z[i]);
      const Eigen::Vector3d p = R * P + t;
      if (!(p.z() > 1e-6)) continue;
      const Eigen::Vector3d dp = R * (v + w.cross(P));
      const double iz = 1.0 / p.z();
      const double du = ctx.fx * (dp.x() - p.x() * dp.z() * iz) * iz;
      const double dv = ctx.fy * (dp.y() - p.y() * dp.z() * iz) * iz;
      worst = std::max(worst, std::sqrt(du * du + dv * dv));
    }
    return worst;
  }

  /// Prior on the right increment: e = log(T_prior^-1 T), cost 1/2 e^T L e, with
  /// de/d(delta) = J_r^-1(e) (right Jacobian inverse).
  struct Prior {
    bool active = false;
    SE3d mean_inv;
    Matrix6d info;
    double cost(const SE3d& T) const {
      if (!active) return 0;
      const Vector6d e = (mean_inv * T).log();
      return 0.5 * e.dot(info * e);
    }
    void add(const SE3d& T, Matrix6d& H, Vector6d& g) const {
      if (!active) return;
      const Vector6d e = (mean_inv * T).log();
      const Matrix6d J = SE3d::rightJacobianInverse(e);
      H += J.transpose() * info * J;
      g += J.transpose() * info * e;
    }
  };

  /// Covariance of the right increment, a spatial HAC ("sandwich") estimate: the scores
  /// g_i = w_i r_i J_i^T / sigma^2 of neighbouring pixels are correlated (interpolation,
  /// gradients, depth noise entering through the warp), so M = sum_ij k_ij g_i g_j^T with a
  /// Bartlett kernel k over a (2R+1)^2 window (Conley 1999), Sigma = H^-1 M H^-1.
  ///
  /// Scores live in slots of score_field, 8 floats each, and pixel_index maps a pixel to its
  /// slot. With the photometric term alone a slot is the residual's own index, so the scores
  /// are written in order and the points with a score are exactly the residuals of each chunk;
  /// with the depth term too, both terms of a point add into the point's slot.
  Matrix6d scoreCovariance(float sigma, float depth_sigma, int radius) {
    const ReferencePoints& pts = *ctx.ref;
    const int w = ctx.cur_intensity->width(), h = ctx.cur_intensity->height();
    const std::size_t npix = static_cast<std::size_t>(w) * h;
    const std::size_t n = pts.size();
    const bool by_point = use_depth && dbuf.count >= 6;
    // pixel_index is -1 everywhere between calls (the entries set here are reset at the end),
    // so only a larger image than any before needs a fill of the whole image.
    if (pixel_index.size() < npix) pixel_index.assign(npix, -1);
    // Scores padded to 8 floats per slot: the window sums below are then one 8-wide
    // multiply-add per neighbour. Only the depth term adds to a point's photometric score, so
    // only then are the slots zeroed first; otherwise every slot read is written first.
    constexpr int kS = 8;
    // Slot s starts at slots + kS s, and slot -1 (the first one) is all zeros: a pixel_index
    // entry of -1 (no score) then reads zeros, without a branch.
    score_field.resize(kS * (n + 1));
    std::fill(score_field.begin(), score_field.begin() + kS, 0.f);
    float* const slots = score_field.data() + kS;
    if (by_point) {
      parallelChunks([&](int k) {
        std::fill(slots + kS * chunk_begin[k], slots + kS * chunk_end[k], 0.f);
      });
    }
    weighted.resize(std::max(pbuf.r.size(), dbuf.r.size()));
    const bool shifted = std::any_of(std::begin(pending), std::end(pending), [](float x) { return x != 0.f; });
    bool first_term = true;
    auto scatter = [&](const ResidualBuffer& buf, float s, const RobustWeight& wf, double tw) {
      const auto& cnt = counts(buf);
      const float inv = 1.f / s;
      const float scale = static_cast<float>(tw) * inv * inv;
      const bool add = !first_term;
      first_term = false;
      kernels::dispatch(wf, [&](auto kern) {
        // Chunks hold disjoint point ranges, so their writes never overlap.
        parallelChunks([&](int k) {
          const std::size_t b = chunk_begin[k], e = b + cnt[k];
          float* __restrict wr = weighted.data();
          const float* __restrict r = buf.r.data();
          const float* __restrict J[6] = {buf.j[0].data(), buf.j[1].data(), buf.j[2].data(),
                                          buf.j[3].data(), buf.j[4].data(), buf.j[5].data()};
          if (shifted) {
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
          static_assert(kS == 8, "scatterScores8 writes slots of 8 floats");
          const std::size_t done = add ? b : scatterScores8(wr, J, point, by_point ? point : nullptr, pu, pv, w,
                                                            field, index, b, e);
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
    };
    scatter(pbuf, sigma, opt.weight, 1.0);
    if (by_point) scatter(dbuf, depth_sigma, opt.depth_weight, opt.geometric_weight);
    // M = sum_i g_i h_i^T with h_i = sum_j k_ij g_j over the full window around i. The sum
    // over i is estimated from an evenly spaced subset of at most kCentres points, scaled
    // by (all points / subset): unbiased, and the cost no longer grows with the resolution.
    constexpr std::size_t kCentres = 3000;
    const float norm = static_cast<float>(radius + 1);
    float kw[9];
    for (int d = 0; d <= radius; ++d) kw[d] = 1.f - static_cast<float>(d) / norm;
    auto has_score = [&](std::size_t p) { return pixel_index[static_cast<std::size_t>(pts.v[p]) * w + pts.u[p]] >= 0; };
    // Points with a score, per chunk of the point range: the photometric residuals of the chunk,
    // or (with the depth term) counted. The centres are every stride-th of them in point order,
    // whatever the chunking.
    std::vector<std::size_t> seen_before(chunks + 1, 0);
    if (by_point) {
      parallelChunks([&](int k) {
        std::size_t c = 0;
        for (std::size_t p = chunk_begin[k]; p < chunk_end[k]; ++p) c += has_score(p) ? 1 : 0;
        seen_before[k + 1] = c;
      });
    } else {
      for (int k = 0; k < chunks; ++k) seen_before[k + 1] = chunk_np[k];
    }
    for (int k = 0; k < chunks; ++k) seen_before[k + 1] += seen_before[k];
    const std::size_t valid = seen_before[chunks];
    const std::size_t stride = std::max<std::size_t>(1, valid / kCentres);
    // Kernel weight of each window offset, row by row: k(du, dv) = k(du) k(dv); the weight of
    // offset (du, dv) is kk_at(du, dv).
    const int span = 2 * radius + 1;
    float kk_table[17 * 17];
    for (int dv = -radius; dv <= radius; ++dv)
      for (int du = -radius; du <= radius; ++du)
        kk_table[(dv + radius) * span + du + radius] = kw[dv < 0 ? -dv : dv] * kw[du < 0 ? -du : du];
    auto kk_at = [&](int du, int dv) { return kk_table[(dv + radius) * span + du + radius]; };
    // Double accumulators (float sums of many products lost positive semi-definiteness), a
    // row of 6 padded to 8 so that a centre's outer product is six vector multiply-adds.
    typedef double DLanes __attribute__((vector_size(kS * sizeof(double))));
    std::vector<std::array<DLanes, 6>> Mk(chunks);
    std::vector<std::size_t> centres_k(chunks, 0);
    // A padded score is one V8: one multiply-add per neighbour.
    static_assert(kS * sizeof(float) == sizeof(V8), "a score slot is one V8");
    // Adds g_i h_i^T of the centre at pixel (u, v) with score slot gi to Md.
    auto centre = [&](int u, int v, const float* gi, std::array<DLanes, 6>& Md) {
      V8 hs = {0, 0, 0, 0, 0, 0, 0, 0};  // at most 25 terms: float suffices
      const float* field = slots;
      if (v >= radius && v + radius < h && u >= radius && u + radius < w) {
        // The whole window inside the image: no bounds checks, and a pixel without a score
        // reads the zero slot -1 instead of branching. The terms are summed in the same order
        // as below.
        const std::int32_t* row = &pixel_index[static_cast<std::size_t>(v - radius) * w + (u - radius)];
        const float* kk = kk_table;
        for (int dv = 0; dv < span; ++dv, row += w) {
          for (int du = 0; du < span; ++du) {
            V8 gj;
            std::memcpy(&gj, field + kS * static_cast<std::ptrdiff_t>(row[du]), sizeof(gj));
            hs += *kk++ * gj;
          }
        }
      } else {
        for (int dv = -radius; dv <= radius; ++dv) {
          const int vv = v + dv;
          if (vv < 0 || vv >= h) continue;
          const std::int32_t* row = &pixel_index[static_cast<std::size_t>(vv) * w];
          for (int du = -radius; du <= radius; ++du) {
            const int uu = u + du;
            if (uu < 0 || uu >= w) continue;
            const std::int32_t q = row[uu];
            if (q < 0) continue;
            V8 gj;
            std::memcpy(&gj, field + kS * static_cast<std::size_t>(q), sizeof(gj));
            hs += kk_at(du, dv) * gj;
          }
        }
      }
      const DLanes hd = __builtin_convertvector(hs, DLanes);
      for (int a = 0; a < 6; ++a) Md[a] += static_cast<double>(gi[a]) * hd;
    };
    parallelChunks([&](int k) {
      std::array<DLanes, 6>& Md = Mk[k];
      for (DLanes& row : Md) row = DLanes{0, 0, 0, 0, 0, 0, 0, 0};
      // Centres are the points with a score whose rank (in point order) is a multiple of
      // stride: skip counts those before the next one.
      std::size_t skip = (stride - seen_before[k] % stride) % stride;
      if (!by_point) {  // the slots of chunk k are its residuals, in point order
        const std::size_t b = chunk_begin[k], e = b + chunk_np[k];
        for (std::size_t i = b + skip; i < e; i += stride) {
          const std::int32_t p = pbuf.point[i];
          centre(pts.u[p], pts.v[p], slots + kS * i, Md);
          ++centres_k[k];
        }
        return;
      }
      for (std::size_t p = chunk_begin[k]; p < chunk_end[k]; ++p) {
        if (!has_score(p)) continue;
        if (skip > 0) {
          --skip;
          continue;
        }
        skip = stride - 1;
        centre(pts.u[p], pts.v[p], slots + kS * p, Md);
        ++centres_k[k];
      }
    });
    // Back to -1 everywhere for the next call.
    parallelChunks([&](int k) {
      if (!by_point) {
        const std::size_t b = chunk_begin[k], e = b + chunk_np[k];
        for (std::size_t i = b; i < e; ++i) {
          const std::int32_t p = pbuf.point[i];
          pixel_index[static_cast<std::size_t>(pts.v[p]) * w + pts.u[p]] = -1;
        }
        return;
      }
      for (std::size_t p = chunk_begin[k]; p < chunk_end[k]; ++p)
        pixel_index[static_cast<std::size_t>(pts.v[p]) * w + pts.u[p]] = -1;
    });
    double Md[36] = {};
    std::size_t centres = 0;
    for (int k = 0; k < chunks; ++k) {  // fixed order: deterministic
      for (int a = 0; a < 6; ++a)
        for (int c = 0; c < 6; ++c) Md[6 * a + c] += Mk[k][a][c];
      centres += centres_k[k];
    }
    const Matrix6d X = Eigen::Map<const Eigen::Matrix<double, 6, 6, Eigen::RowMajor>>(Md);
    const double scale = centres ? static_cast<double>(valid) / static_cast<double>(centres) : 0.0;
    const Matrix6d M = 0.5 * scale * (X + X.transpose());
    return M;
  }
};

Aligner::Aligner(const RgbdFrame& reference, const RgbdFrame& current, const AlignOptions& options)
    : impl_(new Impl(reference, current, options)) {}

Aligner::~Aligner() { delete impl_; }

NormalEquations Aligner::linearize(int level, const SE3d& T, float* sigma, float* depth_sigma) {
  Impl& m = *impl_;
  if (level < 0 || level >= m.opt.levels)
    bad("level: expected 0.." + std::to_string(m.opt.levels - 1) + ", got " + std::to_string(level));
  m.setLevel(level);
  m.evaluate(T);
  float s = sigma ? *sigma : -1.f, sd = depth_sigma ? *depth_sigma : -1.f;
  NormalEquations ne = m.linearizeCurrent(s, sd);
  if (sigma) *sigma = s;
  if (depth_sigma) *depth_sigma = sd;
  return ne;
}

AlignResult Aligner::run(const SE3d& initial, const SE3d* prior_mean) {
  Impl& m = *impl_;
  const AlignOptions& opt = m.opt;
  AlignResult res;
  res.T_cur_ref = initial;
  Impl::Prior prior;
  prior.active = !opt.prior_information.isZero(0.0);
  prior.mean_inv = (prior_mean ? *prior_mean : initial).inverse();
  prior.info = opt.prior_information;

  SE3d T = initial;
  float sigma = -1.f, depth_sigma = -1.f;
  NormalEquations ne;  // data normal equations at T on the last processed level
  bool have_final = false;
  AlignStatus status = AlignStatus::TooFewResiduals;
  const std::size_t min_res = static_cast<std::size_t>(opt.min_residuals);

  for (int l = opt.levels - 1; l >= opt.finest_level; --l) {
    LevelStatistics st;
    st.level = l;
    m.setLevel(l);
    st.points = m.ctx.ref->size();
    const bool finest = (l == opt.finest_level);
    m.evaluate(T);
    if (m.pbuf.count < min_res) {
      st.skipped = true;
      st.residuals = m.pbuf.count;
      res.levels.push_back(st);
      have_final = false;
      continue;
    }
    // Each level starts its scale afresh: residual scales differ between levels.
    sigma = -1.f;
    depth_sigma = -1.f;
    ne = m.linearizeCurrent(sigma, depth_sigma);
    std::size_t n_ref = m.pbuf.count, nd_ref = m.dbuf.count;
    double cost = ne.cost + prior.cost(T);
    st.initial_cost = cost;
    double lambda = opt.lm_initial_lambda;
    status = AlignStatus::MaxIterations;
    const int max_it = opt.iterationsAt(l);
    bool level_done = false;
    int it = 0;
    while (it < max_it && !level_done) {
      ++it;
      Matrix6d H = ne.H;
      Vector6d g = ne.b;
      prior.add(T, H, g);
      if (opt.solver == Solver::LevenbergMarquardt) H.diagonal() *= (1.0 + lambda);
      const Vector6d delta = -H.ldlt().solve(g);
      if (!delta.allFinite()) {
        status = AlignStatus::NonFiniteStep;
        break;
      }
      const SE3d T_new = T * SE3d::exp(delta);
      st.costs.push_back(cost);
      st.step_norms.push_back(delta.norm());
      if (opt.step_pixel_tolerance > 0 && m.stepPixels(T, delta) < opt.step_pixel_tolerance) {
        // A sub-pixel-tolerance step changes neither the cost nor the estimate measurably:
        // take it without the evaluation, whose cost is that of a whole iteration. The
        // buffers (statistics, covariance) stay those at the previous estimate.
        T = T_new;
        for (int a = 0; a < 6; ++a) m.pending[a] = static_cast<float>(delta(a));
        status = AlignStatus::Converged;
        break;
      }
      m.evaluate(T_new, sigma, depth_sigma);
      const bool enough = m.pbuf.count >= min_res;
      const double cost_new =
          enough ? m.dataCost(n_ref, nd_ref) + prior.cost(T_new) : std::numeric_limits<double>::infinity();
      if (cost_new <= cost) {
        T = T_new;
        const double decrease = cost - cost_new;
        ne = m.linearizeCurrent(sigma, depth_sigma);
        n_ref = m.pbuf.count;
        nd_ref = m.dbuf.count;
        cost = ne.cost + prior.cost(T);
        lambda = std::max(lambda * opt.lm_lambda_down, 1e-12);
        if (delta.norm() < opt.step_tolerance || decrease <= opt.cost_tolerance * std::abs(cost_new)) {
          status = AlignStatus::Converged;
          level_done = true;
        }
      } else {
        // The step did not lower the cost: restore the buffers at T where they are still
        // needed (the next LM step, the covariance of the finest level) and either stop (GN)
        // or damp more (LM).
        if (opt.solver == Solver::LevenbergMarquardt || finest) m.evaluate(T);
        if (opt.solver == Solver::GaussNewton) {
          status = AlignStatus::Converged;
          level_done = true;
        } else {
          lambda *= opt.lm_lambda_up;
          if (lambda > opt.lm_max_lambda) {
            status = AlignStatus::Converged;
            level_done = true;
          }
        }
      }
    }
    st.iterations = it;
    st.final_cost = cost;
    st.residuals = m.pbuf.count;
    st.depth_residuals = m.use_depth ? m.dbuf.count : 0;
    st.sigma = sigma;
    st.depth_sigma = depth_sigma;
    res.iterations += it;
    res.levels.push_back(st);
    have_final = finest;
    res.cost = cost;
    if (status == AlignStatus::NonFiniteStep) break;
  }

  res.T_cur_ref = T;
  const auto& pts = *m.ctx.ref;
  res.valid_ratio = pts.size() ? static_cast<double>(m.pbuf.count) / static_cast<double>(pts.size()) : 0.0;
  if (m.pbuf.count > 0) {
    std::size_t agree = 0;
    for (int k = 0; k < m.chunks; ++k) {
      const std::size_t e = m.chunk_begin[k] + m.chunk_np[k];
      for (std::size_t i = m.chunk_begin[k]; i < e; ++i) agree += std::abs(m.pbuf.r[i]) < opt.inlier_threshold ? 1 : 0;
    }
    res.inlier_ratio = static_cast<double>(agree) / static_cast<double>(m.pbuf.count);
  }
  if (status != AlignStatus::NonFiniteStep) {
    if (!have_final) {
      status = AlignStatus::TooFewResiduals;
    } else if (res.valid_ratio < opt.min_valid_ratio) {
      status = AlignStatus::TooFewResiduals;
    }
  }
  if ((status == AlignStatus::Converged || status == AlignStatus::MaxIterations) && have_final &&
      res.inlier_ratio < opt.min_inlier_ratio)
    status = AlignStatus::Inconsistent;
  // Divergence: how far the estimate moved from the initial guess.
  const Vector6d moved = (initial.inverse() * T).log();
  if (status == AlignStatus::Converged || status == AlignStatus::MaxIterations) {
    if (moved.head<3>().norm() > opt.max_translation || moved.tail<3>().norm() > opt.max_rotation)
      status = AlignStatus::Diverged;
  }
  // Information and covariance at the final estimate.
  if (have_final) {
    Matrix6d H = ne.H;
    Vector6d g = ne.b;
    // Degeneracy of the data alone, scale-free: eigenvalues of D^-1/2 H D^-1/2.
    const Eigen::Matrix<double, 6, 1> d = H.diagonal();
    if (status == AlignStatus::Converged || status == AlignStatus::MaxIterations) {
      if (!(d.minCoeff() > 0)) {
        status = AlignStatus::Degenerate;
      } else {
        const Eigen::Matrix<double, 6, 1> s = d.cwiseSqrt().cwiseInverse();
        const Matrix6d Hn = s.asDiagonal() * H * s.asDiagonal();
        Eigen::SelfAdjointEigenSolver<Matrix6d> es(Hn, Eigen::EigenvaluesOnly);
        if (es.eigenvalues()(0) < opt.degenerate_threshold) status = AlignStatus::Degenerate;
      }
    }
    Matrix6d M = Matrix6d::Zero();
    const bool hac = opt.covariance_window > 0 && m.pbuf.count > 0;
    if (hac) M = m.scoreCovariance(sigma, depth_sigma, opt.covariance_window);
    prior.add(T, H, g);
    if (prior.active) {
      const Vector6d e = (prior.mean_inv * T).log();
      const Matrix6d J = SE3d::rightJacobianInverse(e);
      M += J.transpose() * opt.prior_information * J;
    }
    res.information = H;
    Eigen::LDLT<Matrix6d> ldlt(H);
    const Matrix6d Hinv = ldlt.solve(Matrix6d::Identity());
    if (Hinv.allFinite()) {
      res.covariance = hac ? Matrix6d(Hinv * M * Hinv) : Hinv;
      res.covariance = (0.5 * (res.covariance + res.covariance.transpose())).eval();  // no aliasing
      const Matrix6d A = T.Adj();
      res.covariance_left = A * res.covariance * A.transpose();
      const double tr = (res.covariance * H).trace() / 6.0;
      res.inflation = std::isfinite(tr) ? tr : 1.0;
    } else if (status == AlignStatus::Converged || status == AlignStatus::MaxIterations) {
      status = AlignStatus::Degenerate;
    }
  }
  if (!res.covariance.allFinite() || res.covariance.isZero(0.0)) {
    res.covariance = Matrix6d::Identity() * 1e6;  // "nothing known": never a confident zero
    res.covariance_left = res.covariance;
  }
  res.status = status;
  res.ok = (status == AlignStatus::Converged || status == AlignStatus::MaxIterations);
  return res;
}

AlignResult align(const RgbdFrame& reference, const RgbdFrame& current, const AlignOptions& options,
                  const SE3d& initial, const SE3d* prior_mean) {
  Aligner a(reference, current, options);
  return a.run(initial, prior_mean);
}

}  // namespace densevo
