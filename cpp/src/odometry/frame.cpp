#include "densevo/odometry/frame.hpp"

#include "densevo/parallel/thread_pool.hpp"
#include "densevo/simd/dispatch.hpp"
#include "frame_kernels.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <stdexcept>
#include <string>

#define DENSEVO_ROWS_NAMESPACE generic
#include "frame_rows.inc"
#undef DENSEVO_ROWS_NAMESPACE

namespace densevo {

namespace {
/// Below this many pixels reference selection runs serially (as the passes of pyramid.cpp).
constexpr std::size_t kMinParallelPixels = 8192;
}  // namespace

struct RgbdFrame::Level {
  Image<float> intensity;
  Image<float> depth;
  std::unique_ptr<Image<Texel4>> intensity_gradient;
  std::unique_ptr<Image<Texel4>> depth_gradient;
  std::vector<std::pair<SelectionParams, std::unique_ptr<ReferencePoints>>> references;
};

const char* toString(SelectionRule r) {
  switch (r) {
    case SelectionRule::Threshold: return "threshold";
    case SelectionRule::Adaptive: return "adaptive";
  }
  return "?";
}

SelectionRule parseSelectionRule(const std::string& s) {
  if (s == "threshold") return SelectionRule::Threshold;
  if (s == "adaptive") return SelectionRule::Adaptive;
  throw std::invalid_argument("selection: expected 'threshold' or 'adaptive', got '" + s + "'");
}

void SelectionParams::validate() const {
  if (!(min_gradient >= 0.f) || !std::isfinite(min_gradient))
    throw std::invalid_argument("min_gradient: expected a finite value >= 0");
  if (rule != SelectionRule::Threshold && rule != SelectionRule::Adaptive)
    throw std::invalid_argument("selection: unknown rule");
  if (block < 2 || block > 4096) throw std::invalid_argument("selection_block: expected 2..4096, got " + std::to_string(block));
  if (!(block_factor >= 0.f) || !std::isfinite(block_factor))
    throw std::invalid_argument("selection_block_factor: expected a finite value >= 0");
  if (!(floor > 0.f) || !std::isfinite(floor)) throw std::invalid_argument("selection_floor: expected a finite value > 0");
  if (!(density > 0.f && density <= 1.f)) throw std::invalid_argument("selection_density: expected a value in (0, 1]");
}

void FrameOptions::validate() const {
  if (!(min_depth >= 0.f) || !std::isfinite(min_depth))
    throw std::invalid_argument("min_depth must be finite and >= 0, got " + std::to_string(min_depth));
  if (!(max_depth > min_depth))
    throw std::invalid_argument("max_depth must be > min_depth, got " + std::to_string(max_depth));
  if (threads < 1 || threads > 256) throw std::invalid_argument("threads: expected 1..256, got " + std::to_string(threads));
  if (finest_level < 0 || finest_level > 11)
    throw std::invalid_argument("finest_level: expected 0..11, got " + std::to_string(finest_level));
}

RgbdFrame::RgbdFrame(const PinholeCamera& camera, const ColorInput& color, const DepthInput& depth,
                     const FrameOptions& options)
    : camera_(camera), options_(options) {
  options_.validate();
  if (color.data == nullptr) throw std::invalid_argument("image: no data");
  if (depth.data == nullptr) throw std::invalid_argument("depth: no data");
  if (color.channels != 1 && color.channels != 3)
    throw std::invalid_argument("image: expected 1 (gray) or 3 (RGB) channels, got " + std::to_string(color.channels));
  if (color.width != depth.width || color.height != depth.height)
    throw std::invalid_argument("depth: size " + std::to_string(depth.width) + "x" + std::to_string(depth.height) +
                                " does not match image size " + std::to_string(color.width) + "x" +
                                std::to_string(color.height));
  if (color.width != camera.width() || color.height != camera.height())
    throw std::invalid_argument("image: size " + std::to_string(color.width) + "x" + std::to_string(color.height) +
                                " does not match camera size " + std::to_string(camera.width()) + "x" +
                                std::to_string(camera.height()));
  if (!(depth.scale > 0) || !std::isfinite(depth.scale))
    throw std::invalid_argument("depth_scale must be finite and > 0, got " + std::to_string(depth.scale));

  const int threads = options_.threads;
  if (options_.finest_level >= maxLevels())
    throw std::invalid_argument("finest_level: a " + std::to_string(width()) + "x" + std::to_string(height()) +
                                " frame has levels 0.." + std::to_string(maxLevels() - 1) + ", got " +
                                std::to_string(options_.finest_level));
  std::size_t valid = 0;
  if (options_.finest_level >= 1 && !camera.hasDistortion() && !options_.smooth) {
    // Never used at full resolution and nothing to undistort: level 1 straight from the input
    // (the same values as downsampling level 0), level 0 stays empty.
    auto l1 = std::make_unique<Level>();
    valid = halfFromInput(color, depth, options_.min_depth, options_.max_depth, l1->intensity, l1->depth, threads);
    valid_depth_ratio_ = static_cast<float>(valid) / static_cast<float>(l1->depth.size());
    levels_.push_back(nullptr);
    levels_.push_back(std::move(l1));
    return;
  }
  Image<float> gray = intensityFromColor(color, threads);
  if (options_.finest_level >= 1 && camera.halfResolutionMap() != nullptr) {
    // Never used at full resolution: resample level 1 from the raw images directly (a quarter
    // of the lookups), level 0 stays empty.
    if (options_.smooth) gray = smoothBinomial(gray.view(), threads);
    const Image<float> z = depthFromInput(depth, options_.min_depth, options_.max_depth, threads);
    auto l1 = std::make_unique<Level>();
    valid = undistortToHalf(gray.view(), z.view(), *camera.halfResolutionMap(), l1->intensity, l1->depth, threads);
    valid_depth_ratio_ = static_cast<float>(valid) / static_cast<float>(l1->depth.size());
    levels_.push_back(nullptr);
    levels_.push_back(std::move(l1));
    return;
  }
  auto l0 = std::make_unique<Level>();
  if (const UndistortMap* map = camera.undistortMap()) {
    // One pass over the map for both images, depth read straight from the raw input.
    valid = undistortFrame(gray.view(), depth, *map, options_.min_depth, options_.max_depth, l0->intensity,
                           l0->depth, threads);
  } else {
    l0->intensity = std::move(gray);
    l0->depth = depthFromInput(depth, options_.min_depth, options_.max_depth, threads);
    valid = countValid(l0->depth.view(), threads);
  }
  if (options_.smooth) l0->intensity = smoothBinomial(l0->intensity.view(), threads);
  valid_depth_ratio_ = static_cast<float>(valid) / static_cast<float>(l0->depth.size());
  levels_.push_back(std::move(l0));
}

RgbdFrame::~RgbdFrame() = default;

int RgbdFrame::maxLevels() const {
  int n = 1;
  while ((camera_.width() >> n) >= 8 && (camera_.height() >> n) >= 8) ++n;
  return n;
}

RgbdFrame::Level& RgbdFrame::level(int l) const {
  if (l < 0 || l >= maxLevels())
    throw std::invalid_argument("level " + std::to_string(l) + " outside [0, " + std::to_string(maxLevels() - 1) +
                                "] for a " + std::to_string(width()) + "x" + std::to_string(height()) + " frame");
  if (l < static_cast<int>(levels_.size()) && !levels_[static_cast<std::size_t>(l)])
    throw std::invalid_argument("level " + std::to_string(l) + " is below this frame's finest_level " +
                                std::to_string(options_.finest_level) + " and was not built");
  while (static_cast<int>(levels_.size()) <= l) {
    const Level& prev = *levels_.back();
    auto next = std::make_unique<Level>();
    next->intensity = downsampleIntensity(prev.intensity.view(), options_.threads);
    next->depth = downsampleDepth(prev.depth.view(), options_.threads);
    levels_.push_back(std::move(next));
  }
  return *levels_[static_cast<std::size_t>(l)];
}

const Image<float>& RgbdFrame::intensity(int l) const {
  std::lock_guard<std::mutex> lock(mutex_);
  return level(l).intensity;
}

const Image<float>& RgbdFrame::depth(int l) const {
  std::lock_guard<std::mutex> lock(mutex_);
  return level(l).depth;
}

const Image<Texel4>& RgbdFrame::intensityGradient(int l) const {
  std::lock_guard<std::mutex> lock(mutex_);
  Level& lv = level(l);
  if (!lv.intensity_gradient)
    lv.intensity_gradient = std::make_unique<Image<Texel4>>(valueAndGradient(lv.intensity.view(), options_.threads));
  return *lv.intensity_gradient;
}

const Image<Texel4>& RgbdFrame::depthGradient(int l) const {
  std::lock_guard<std::mutex> lock(mutex_);
  Level& lv = level(l);
  if (!lv.depth_gradient) lv.depth_gradient = std::make_unique<Image<Texel4>>(valueAndGradient(lv.depth.view(), options_.threads));
  return *lv.depth_gradient;
}

const ReferencePoints& RgbdFrame::referencePoints(int l, const SelectionParams& params) const {
  std::lock_guard<std::mutex> lock(mutex_);
  Level& lv = level(l);
  for (auto& entry : lv.references)
    if (entry.first == params) return *entry.second;

  const PinholeCamera cam = camera_.atLevel(l);
  lv.references.emplace_back(params, std::make_unique<ReferencePoints>(
                                         selectReferencePoints(lv.intensity.view(), lv.depth.view(), cam, params,
                                                               options_.threads)));
  return *lv.references.back().second;
}

namespace {

/// Pass 1 of selectReferencePoints on one row (frame_rows.inc, compiled for the baseline and
/// for AVX2).
const simd::Kernel<kernels::MarkRowFn> kMarkRow{&kernels::generic::markRow, DENSEVO_AVX2_KERNEL(kernels::avx2::markRow)};

using PointWriter = kernels::PointArrays;

/// Eight pixels at a time with AVX2 (frame_avx2.cpp); the generic path is the scalar loop.
const simd::Kernel<kernels::PackRowFn> kPackRow{nullptr, DENSEVO_AVX2_KERNEL(kernels::avx2::packRow)};

/// Pass 2 on one row: appends the pixels u in [1, w-1) with mask[u] set as points at out[n..],
/// returns the new n. Writes stay below end (the first point of the next row range, which
/// another thread may be writing).
std::size_t packRow(const float* __restrict ir, const float* __restrict zr, const std::uint8_t* __restrict mask,
                    int w, int v, float ifx, float ify, float cx, float cy, const PointWriter& out, std::size_t n,
                    std::size_t end) {
  const float yv = (static_cast<float>(v) - cy) * ify;
  int u = 1;
  if (const kernels::PackRowFn pack8 = kPackRow.get()) u = pack8(ir, zr, mask, u, w, v, ifx, cx, yv, &out, &n, end);
  for (; u < w - 1; ++u) {
    if (!mask[u]) continue;
    const float z = zr[u];
    out.x[n] = (static_cast<float>(u) - cx) * ifx * z;
    out.y[n] = yv * z;
    out.z[n] = z;
    out.intensity[n] = ir[u];
    out.u[n] = u;
    out.v[n] = v;
    ++n;
  }
  return n;
}

const simd::Kernel<kernels::GradientRowFn> kGradientRow{&kernels::generic::gradientRow,
                                                        DENSEVO_AVX2_KERNEL(kernels::avx2::gradientRow)};
const simd::Kernel<kernels::MarkAdaptiveRowFn> kMarkAdaptiveRow{&kernels::generic::markAdaptiveRow,
                                                                DENSEVO_AVX2_KERNEL(kernels::avx2::markAdaptiveRow)};

using FloatBuffer = std::vector<float, DefaultInitAllocator<float>>;

/// Histogram bins of |grad I|^2 for the block statistics: a quarter octave of g^2 each (an
/// eighth of an octave, 9 %, of g), read off the float's exponent and two leading mantissa
/// bits, from 2^-40 (bin 0, which also holds 0 and everything below) to 2^4. Counting into
/// bins has no data-dependent branch, where std::nth_element mispredicts on nearly every
/// element of a small block (about 10x slower at 64 values); and a gain of a power of two
/// moves every value by whole bins.
constexpr int kBins = 176;
constexpr int kBinOffset = (127 - 40) << 2;

int binOf(float g2) {
  std::uint32_t bits;
  std::memcpy(&bits, &g2, sizeof bits);
  return std::clamp(static_cast<int>(bits >> 21) - kBinOffset, 0, kBins - 1);
}

/// The smallest value of bin b (its lower edge).
float binEdge(int b) {
  const std::uint32_t bits = static_cast<std::uint32_t>(b + kBinOffset) << 21;
  float x;
  std::memcpy(&x, &bits, sizeof x);
  return x;
}

/// The k-th smallest (0-based, k < n) of the n values counted in hist, interpolated linearly
/// inside its bin as if the bin's values were spread evenly over it. Bins below `first` are
/// empty (the scan starts there).
float binnedOrderStatistic(const std::uint32_t* hist, int first, std::size_t k) {
  std::size_t below = 0;
  for (int b = first; b < kBins; ++b) {
    if (below + hist[b] > k) {
      const float lo = binEdge(b), hi = binEdge(b + 1);
      const float at = (static_cast<float>(k - below) + 0.5f) / static_cast<float>(hist[b]);
      return lo + (hi - lo) * at;
    }
    below += hist[b];
  }
  return binEdge(kBins);
}

/// The per-column squared thresholds of the adaptive rule (see selectReferencePoints), one row
/// of w floats per row of blocks: t2[by * w + u] for the block of column u. g2 holds |grad I|^2
/// of the interior pixels (frame rows 1..h-2), -1 without depth.
FloatBuffer adaptiveThresholds(const FloatBuffer& g2, int w, int h, const SelectionParams& p, int threads) {
  const int B = p.block;
  const int nbx = (w - 2 + B - 1) / B, nby = (h - 2 + B - 1) / B;
  const std::size_t nblocks = static_cast<std::size_t>(nbx) * static_cast<std::size_t>(nby);
  // Per block, over its pixels of even offset (a quarter of them, enough for a median and
  // four times cheaper): the median of g^2 and the budget's quantile of g^2 (from a histogram
  // in quarter octaves), the sum of g and the count. Blocks are independent and the sums are
  // added in block order: the same result for any thread count.
  std::vector<float> median2(nblocks, 0.f), quantile2(nblocks, 0.f);
  std::vector<double> sum_g(nblocks, 0.0);
  std::vector<std::size_t> count(nblocks, 0);
  parallelFor(threads, nby, [&](int by) {
    // Zeroed once; each block counts into bins [lo, hi] and clears them again, and the scans
    // start at lo: a block's 64 samples fill a few of the 176 bins, and scanning and clearing
    // all of them cost more than counting.
    std::uint32_t hist[kBins];
    std::fill(hist, hist + kBins, 0u);
    const int v0 = 1 + by * B, v1 = std::min(v0 + B, h - 1);
    for (int bx = 0; bx < nbx; ++bx) {
      const int u0 = 1 + bx * B, u1 = std::min(u0 + B, w - 1);
      std::size_t n = 0;
      double s = 0;
      int lo = kBins, hi = -1;
      for (int v = v0; v < v1; v += 2) {
        const float* row = g2.data() + static_cast<std::ptrdiff_t>(v) * w;
        for (int u = u0; u < u1; u += 2) {
          const float x = row[u];
          if (x < 0.f) continue;  // no depth
          const int bin = binOf(x);
          ++hist[bin];
          lo = std::min(lo, bin);
          hi = std::max(hi, bin);
          s += static_cast<double>(std::sqrt(x));
          ++n;
        }
      }
      const std::size_t b = static_cast<std::size_t>(by) * nbx + bx;
      count[b] = n;
      sum_g[b] = s;
      if (n == 0) continue;
      // The budget: the k-th largest of the block's sample, so that about `density` of its
      // pixels pass at most; none with density = 1.
      const std::size_t k =
          std::max<std::size_t>(1, static_cast<std::size_t>(static_cast<double>(p.density) * static_cast<double>(n)));
      median2[b] = binnedOrderStatistic(hist, lo, n / 2);
      quantile2[b] = p.density < 1.f ? binnedOrderStatistic(hist, lo, n - std::min(k, n)) : 0.f;
      std::fill(hist + lo, hist + hi + 1, 0u);
    }
  });
  double total_g = 0;
  std::size_t sampled = 0;
  for (std::size_t b = 0; b < nblocks; ++b) {
    total_g += sum_g[b];
    sampled += count[b];
  }
  // No pixel with depth: nothing passes (g2 < 0 everywhere).
  const float scale = sampled > 0 ? static_cast<float>(total_g / static_cast<double>(sampled)) : 0.f;

  FloatBuffer columns(static_cast<std::size_t>(nby) * static_cast<std::size_t>(w));
  for (int by = 0; by < nby; ++by) {
    float* row = columns.data() + static_cast<std::ptrdiff_t>(by) * w;
    row[0] = row[w - 1] = INFINITY;  // the border is never read
    for (int bx = 0; bx < nbx; ++bx) {
      const std::size_t b = static_cast<std::size_t>(by) * nbx + bx;
      const float t = p.block_factor * std::sqrt(median2[b]) + p.floor * scale;
      const float t2 = std::max(t * t, quantile2[b]);
      const int u0 = 1 + bx * B, u1 = std::min(u0 + B, w - 1);
      for (int u = u0; u < u1; ++u) row[u] = t2;
    }
  }
  return columns;
}

}  // namespace

ReferencePoints selectReferencePoints(const ImageView<const float>& I, const ImageView<const float>& Z,
                                      const PinholeCamera& cam, const SelectionParams& params, int threads) {
  if (I.width != Z.width || I.height != Z.height || I.width != cam.width() || I.height != cam.height())
    throw std::invalid_argument("selectReferencePoints: intensity, depth and camera sizes differ");
  params.validate();
  const int w = I.width, h = I.height;
  ReferencePoints pts;
  if (w < 3 || h < 3) return pts;
  const float g2min = params.min_gradient * params.min_gradient;
  const bool depth_term = params.depth_term;
  const float ifx = static_cast<float>(1.0 / cam.fx()), ify = static_cast<float>(1.0 / cam.fy());
  const float cx = static_cast<float>(cam.cx()), cy = static_cast<float>(cam.cy());

  // Rows 1 .. h-2 in contiguous ranges. Pass 1 marks the selected pixels of each range and
  // counts them; pass 2 writes each range's points at its offset (the prefix sum of the counts
  // before it), so the points are in raster order for any split and are written in place,
  // without growing six vectors element by element. Pass 1 has no data-dependent branch.
  const int rows = h - 2;
  threads = std::clamp(threads, 1, 256);
  const bool parallel = threads > 1 && I.size() >= kMinParallelPixels;
  const int parts = parallel ? std::min(8 * threads, rows) : 1;
  const int run_threads = parallel ? threads : 1;
  auto rangeBegin = [&](int k) { return 1 + static_cast<int>(static_cast<long long>(rows) * k / parts); };
  std::vector<std::uint8_t, DefaultInitAllocator<std::uint8_t>> keep(I.size());  // written before read
  std::vector<std::size_t> count(static_cast<std::size_t>(parts), 0);

  if (params.rule == SelectionRule::Adaptive) {
    // Pass 0: |grad I|^2 of every interior pixel (-1 without depth); then the thresholds of the
    // blocks from their statistics; pass 1 marks against them.
    FloatBuffer g2(I.size());  // rows 1..h-2, columns 1..w-2 written before read
    parallelFor(run_threads, parts, [&](int k) {
      const kernels::GradientRowFn grad = kGradientRow.get();
      for (int v = rangeBegin(k); v < rangeBegin(k + 1); ++v)
        grad(I.row(v), I.row(v - 1), I.row(v + 1), Z.row(v), g2.data() + static_cast<std::ptrdiff_t>(v) * w, w);
    });
    const FloatBuffer t2 = adaptiveThresholds(g2, w, h, params, run_threads);
    parallelFor(run_threads, parts, [&](int k) {
      const kernels::MarkAdaptiveRowFn mark = kMarkAdaptiveRow.get();
      const int wl = w;
      const bool dt = depth_term;
      int n = 0;
      for (int v = rangeBegin(k); v < rangeBegin(k + 1); ++v) {
        const float* t2row = t2.data() + static_cast<std::ptrdiff_t>((v - 1) / params.block) * wl;
        std::uint8_t* mask = keep.data() + static_cast<std::ptrdiff_t>(v) * wl;
        n += mark(g2.data() + static_cast<std::ptrdiff_t>(v) * wl, t2row, Z.row(v), Z.row(v - 1), Z.row(v + 1), mask,
                  wl, dt && (v & 1) == 0);
      }
      count[static_cast<std::size_t>(k)] = static_cast<std::size_t>(n);
    });
  } else {
    parallelFor(run_threads, parts, [&](int k) {
      const int wl = w;
      const float g2 = g2min;
      const bool dt = depth_term;
      const kernels::MarkRowFn mark = kMarkRow.get();
      int n = 0;
      for (int v = rangeBegin(k); v < rangeBegin(k + 1); ++v) {
        const float* ir = I.row(v);
        const float* iu = I.row(v - 1);
        const float* id = I.row(v + 1);
        const float* zr = Z.row(v);
        const float* zu = Z.row(v - 1);
        const float* zd = Z.row(v + 1);
        std::uint8_t* mask = keep.data() + static_cast<std::ptrdiff_t>(v) * wl;
        n += mark(ir, iu, id, zr, zu, zd, mask, wl, g2, dt && (v & 1) == 0);
      }
      count[static_cast<std::size_t>(k)] = static_cast<std::size_t>(n);
    });
  }

  std::vector<std::size_t> offset(static_cast<std::size_t>(parts) + 1, 0);
  for (int k = 0; k < parts; ++k) offset[k + 1] = offset[k] + count[k];
  const std::size_t total = offset[parts];
  for (auto* vec : {&pts.x, &pts.y, &pts.z, &pts.intensity}) vec->resize(total);
  pts.u.resize(total);
  pts.v.resize(total);

  const PointWriter out{pts.x.data(), pts.y.data(), pts.z.data(), pts.intensity.data(), pts.u.data(), pts.v.data()};
  parallelFor(run_threads, parts, [&](int k) {
    if (count[k] == 0) return;
    std::size_t n = offset[k];
    for (int v = rangeBegin(k); v < rangeBegin(k + 1); ++v) {
      const std::uint8_t* mask = keep.data() + static_cast<std::ptrdiff_t>(v) * w;
      n = packRow(I.row(v), Z.row(v), mask, w, v, ifx, ify, cx, cy, out, n, offset[k + 1]);
    }
  });
  return pts;
}

}  // namespace densevo
