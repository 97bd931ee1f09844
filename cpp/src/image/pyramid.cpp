#include "densevo/image/pyramid.hpp"

#include "densevo/parallel/thread_pool.hpp"
#include "densevo/simd/dispatch.hpp"
#include "pyramid_kernels.hpp"

#include <algorithm>
#include <atomic>
#include <climits>
#include <cmath>
#include <cstring>
#include <limits>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <vector>

#define DENSEVO_ROWS_NAMESPACE generic
#include "pyramid_rows.inc"
#undef DENSEVO_ROWS_NAMESPACE

namespace densevo {

namespace {
// The row loops of pyramid_rows.inc, compiled for the baseline and for AVX2.
const simd::Kernel<kernels::GrayFromRgbRowFn> kGrayFromRgbRow{&kernels::generic::grayFromRgbRow,
                                                              DENSEVO_AVX2_KERNEL(kernels::avx2::grayFromRgbRow)};
const simd::Kernel<kernels::DepthFromU16RowFn> kDepthFromU16Row{&kernels::generic::depthFromU16Row,
                                                                DENSEVO_AVX2_KERNEL(kernels::avx2::depthFromU16Row)};
/// AVX2: 8 means per step from two deinterleaving loads per row, where the compiler's
/// vectorisation permutes every load (the same bits).
const simd::Kernel<kernels::DownsampleIntensityRowFn> kDownsampleIntensityRow{
    nullptr, DENSEVO_AVX2_KERNEL(kernels::avx2::downsampleIntensityRow)};
/// AVX2: 8 texels per step with the scalar loop's operations (bit-identical); the records
/// stored whole instead of field by field, which the compiler does not do.
const simd::Kernel<kernels::GradientRowFn> kGradientRow{nullptr, DENSEVO_AVX2_KERNEL(kernels::avx2::gradientRow)};

constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

/// Below this many pixels a pass runs serially: waking the pool's workers costs tens of
/// microseconds, about what such a pass takes on one core.
constexpr std::size_t kMinParallelPixels = 8192;

/// Calls f(row_begin, row_end) over [0, rows): once serially, or on several ranges (four per
/// thread, so a descheduled thread on a shared machine delays only a small part).
template <class F>
void forRows(int threads, int rows, std::size_t pixels, F&& f) {
  threads = std::clamp(threads, 1, 256);
  if (threads == 1 || rows < 2 || pixels < kMinParallelPixels) {
    f(0, rows);
    return;
  }
  parallelRanges(threads, 8 * threads, rows, f);
}

std::size_t pixelCount(int w, int h) { return static_cast<std::size_t>(std::max(w, 0)) * static_cast<std::size_t>(std::max(h, 0)); }

/// Records the first failing pixel in raster order across concurrently processed row ranges:
/// every range stops at its own first failure and the smallest index wins, so the error
/// reported is the one a serial pass would have thrown.
struct FirstFailure {
  std::atomic<long long> index{LLONG_MAX};
  void record(long long i) {
    long long cur = index.load(std::memory_order_relaxed);
    while (i < cur && !index.compare_exchange_weak(cur, i, std::memory_order_relaxed)) {
    }
  }
  bool any() const { return index.load(std::memory_order_relaxed) != LLONG_MAX; }
};

// ------------------------------------------------------------------ depth sources
// Each loads the 2x2 raw neighbourhood whose top-left pixel has packed index b, as metres with
// missing depth as NaN.

/// Already converted float depth (stride in elements).
struct FloatDepthSource {
  const float* data;
  std::ptrdiff_t stride;
  void load(std::int32_t b, float q[4]) const {
    const float* p = data + b;
    q[0] = p[0];
    q[1] = p[1];
    q[2] = p[stride];
    q[3] = p[stride + 1];
  }
};

/// Packed raw float32 depth (metres), range-checked exactly as depthFromInput does.
struct Float32DepthSource {
  const std::uint8_t* data;
  std::ptrdiff_t row_bytes;
  float min_depth, max_depth;
  void load(std::int32_t b, float q[4]) const {
    const std::uint8_t* p = data + 4 * static_cast<std::ptrdiff_t>(b);
    std::memcpy(&q[0], p, 2 * sizeof(float));
    std::memcpy(&q[2], p + row_bytes, 2 * sizeof(float));
    for (int k = 0; k < 4; ++k) q[k] = ((q[k] >= min_depth) & (q[k] <= max_depth)) ? q[k] : kNaN;
  }
};

/// One undistorted depth pixel from its raw 2x2 neighbourhood (see undistortDepth).
template <class Src>
inline float undistortDepthPixel(const Src& src, std::int32_t b, float ax, float ay) {
  float q[4];
  src.load(b, q);
  const float a = q[0], bb = q[1], c = q[2], d = q[3];
  // NaN (missing) fails every comparison, so "all valid and within 2 %" is false then.
  const float lo = std::min(std::min(a, bb), std::min(c, d));
  const float hi = std::max(std::max(a, bb), std::max(c, d));
  const bool all_valid = (a == a) & (bb == bb) & (c == c) & (d == d);
  if (all_valid && hi - lo <= 0.02f * lo) {
    const float top = a + ax * (bb - a);
    const float bot = c + ax * (d - c);
    return top + ay * (bot - top);
  }
  return q[(ay >= 0.5f ? 2 : 0) + (ax >= 0.5f ? 1 : 0)];  // nearest raw pixel
}

/// One undistorted intensity pixel (see undistortIntensity); raw is packed.
inline float undistortIntensityPixel(const ImageView<const float>& raw, const UndistortMap& map, std::size_t i,
                                     float xmax, float ymax) {
  const std::int32_t b = map.base[i];
  if (b >= 0) {
    const float* p = raw.data + b;
    const std::ptrdiff_t stride = raw.stride;
    const float ax = map.ax[i], ay = map.ay[i];
    const float top = p[0] + ax * (p[1] - p[0]);
    const float bot = p[stride] + ax * (p[stride + 1] - p[stride]);
    return top + ay * (bot - top);
  }
  if (raw.width >= 2 && raw.height >= 2)  // outside the raw image: its border, clamped
    return interpolateBilinear(raw, std::clamp(map.src_x[i], 0.f, xmax), std::clamp(map.src_y[i], 0.f, ymax));
  // A single row or column: nearest sample.
  const int x = std::clamp(static_cast<int>(std::lround(map.src_x[i])), 0, raw.width - 1);
  const int y = std::clamp(static_cast<int>(std::lround(map.src_y[i])), 0, raw.height - 1);
  return raw(x, y);
}

// The AVX2 versions of the two pixel functions above, 8 pixels at a time with the same
// operations in the same order (pyramid_avx2.cpp). They start at column u and stop at a group
// of 8 with a pixel outside the raw image (such pixels lie in runs at the row ends) or at the
// row's last 7 pixels, and return where they stopped; the caller does one pixel with the scalar
// code and tries again. The generic path is the scalar code alone.
const simd::Kernel<kernels::UndistortIntensityRowFn> kUndistortIntensityRow{
    nullptr, DENSEVO_AVX2_KERNEL(kernels::avx2::undistortIntensityRow)};
const simd::Kernel<kernels::UndistortDepthRowFn> kUndistortDepthRow{
    nullptr, DENSEVO_AVX2_KERNEL(kernels::avx2::undistortDepthRow)};
/// Both images of undistortToHalf likewise (intensity as above, depth by the rule of
/// downsampleDepthRow).
const simd::Kernel<kernels::UndistortHalfRowFn> kUndistortHalfRow{
    nullptr, DENSEVO_AVX2_KERNEL(kernels::avx2::undistortHalfRow)};

/// Rows [v0, v1) of the undistorted intensity (when `intensity` is not null) and depth (when
/// `depth` is not null) in one pass over the map. Returns the number of valid depths written.
template <class Src>
std::size_t undistortRows(const ImageView<const float>& raw_in, const Src& src_in, const UndistortMap& map,
                          Image<float>* intensity, Image<float>* depth, int v0, int v1) {
  // Local copies: the float stores below could alias members reached through references, which
  // would be reloaded after every store.
  const ImageView<const float> raw = raw_in;
  const Src src = src_in;
  const float xmax = static_cast<float>(raw.width - 1) - 1e-3f;
  const float ymax = static_cast<float>(raw.height - 1) - 1e-3f;
  std::size_t valid = 0;
  const kernels::UndistortIntensityRowFn intensity8 = kUndistortIntensityRow.get();
  const kernels::UndistortDepthRowFn depth8 = std::is_same_v<Src, FloatDepthSource> ? kUndistortDepthRow.get() : nullptr;
  // The last base whose 16-float windows in its row and the next lie inside the raw image (the
  // depth source, when it is read by depth8, has the raw intensity's size and stride).
  const std::ptrdiff_t window_end = raw.stride * (static_cast<std::ptrdiff_t>(raw.height) - 1) - 16;
  for (int v = v0; v < v1; ++v) {
    const std::size_t row = static_cast<std::size_t>(v) * map.width;
    const int width = map.width;
    if (intensity) {
      float* dst = intensity->row(v);
      // The map's row pointers, loaded once (the stores to dst could alias the vectors' members).
      const std::int32_t* base = map.base.data() + row;
      const float* ax = map.ax.data() + row;
      const float* ay = map.ay.data() + row;
      for (int u = 0; u < width; ++u) {
        // Outside the raw image (base < 0, runs at the row ends) the scalar code goes on alone,
        // without a call per pixel.
        if (intensity8 && base[u] >= 0) {
          u = intensity8(raw.data, raw.stride, base, ax, ay, u, width, dst, window_end);
          if (u == width) break;
        }
        dst[u] = undistortIntensityPixel(raw, map, row + u, xmax, ymax);
      }
    }
    if (depth) {
      float* dst = depth->row(v);
      const std::int32_t* base = map.base.data() + row;
      const float* ax = map.ax.data() + row;
      const float* ay = map.ay.data() + row;
      std::size_t n = 0;
      for (int u = 0; u < width; ++u) {
        if constexpr (std::is_same_v<Src, FloatDepthSource>) {
          if (depth8 && base[u] >= 0) {
            u = depth8(src.data, src.stride, base, ax, ay, u, width, dst, &n, window_end);
            if (u == width) break;
          }
        }
        // Outside the raw image -> missing (outside pixels come in runs: predictable).
        const float z = base[u] >= 0 ? undistortDepthPixel(src, base[u], ax[u], ay[u]) : kNaN;
        dst[u] = z;
        n += (z == z) ? 1 : 0;
      }
      valid += n;
    }
  }
  return valid;
}

void checkPackedOfMapSize(const ImageView<const float>& raw, const UndistortMap& map, const char* what) {
  if (raw.stride != raw.width || raw.width != map.width || raw.height != map.height)
    throw std::invalid_argument(std::string(what) + ": expected a packed image of the map's size");
}

}  // namespace

namespace {

/// Row y of intensityFromColor into dst; for float32 input, the first non-finite x, else -1.
int intensityRow(const ColorInput& in, int y, float* __restrict dst) {
  constexpr float kR = 0.299f / 255.f, kG = 0.587f / 255.f, kB = 0.114f / 255.f;
  const std::uint8_t* src = in.data + y * in.row_stride;
  if (in.type == ColorInput::Type::Float32) {
    for (int x = 0; x < in.width; ++x) {
      std::memcpy(&dst[x], src + x * in.pixel_stride, sizeof(float));
      if (!std::isfinite(dst[x])) return x;
    }
  } else if (in.channels == 1) {
    for (int x = 0; x < in.width; ++x) dst[x] = static_cast<float>(src[x * in.pixel_stride]) * (1.f / 255.f);
  } else if (in.pixel_stride == 3 && in.channel_stride == 1) {
    kGrayFromRgbRow.get()(src, in.width, dst);
  } else {
    const std::ptrdiff_t cs = in.channel_stride;
    for (int x = 0; x < in.width; ++x) {
      const std::uint8_t* q = src + x * in.pixel_stride;
      dst[x] = kR * q[0] + kG * q[cs] + kB * q[2 * cs];
    }
  }
  return -1;
}

/// Row y of depthFromInput into dst.
void depthRow(const DepthInput& in, int y, float min_depth, float max_depth, float* __restrict dst) {
  const std::uint8_t* src = static_cast<const std::uint8_t*>(in.data) + y * in.row_stride;
  const float inv_scale = static_cast<float>(1.0 / in.scale);
  if (in.type == DepthInput::Type::UInt16) {
    kDepthFromU16Row.get()(src, in.pixel_stride, in.width, inv_scale, min_depth, max_depth, dst);
    return;
  }
  for (int x = 0; x < in.width; ++x) {
    float z;
    if (in.type == DepthInput::Type::UInt16) {
      std::uint16_t raw;
      std::memcpy(&raw, src + x * in.pixel_stride, sizeof(raw));
      z = static_cast<float>(raw) * inv_scale;
      if (raw == 0) z = kNaN;
    } else {
      std::memcpy(&z, src + x * in.pixel_stride, sizeof(z));
    }
    // Written so that NaN fails the test and becomes missing.
    dst[x] = (z >= min_depth && z <= max_depth) ? z : kNaN;
  }
}

[[noreturn]] void nonFiniteIntensity(long long i, int width, float value) {
  const int x = static_cast<int>(i % width), y = static_cast<int>(i / width);
  throw std::invalid_argument("image: float32 intensities must be finite, got " + std::to_string(value) + " at (" +
                              std::to_string(x) + ", " + std::to_string(y) + ")");
}

void downsampleDepthRow(const float* __restrict r0, const float* __restrict r1, float* __restrict dst, int w);

/// One output row of downsampleIntensity from input rows r0, r1: the 2x2 means.
void downsampleIntensityRow(const float* __restrict r0, const float* __restrict r1, float* __restrict dst, int w) {
  int x = 0;
  if (const kernels::DownsampleIntensityRowFn mean8 = kDownsampleIntensityRow.get()) x = mean8(r0, r1, dst, w);
  for (; x < w; ++x) dst[x] = 0.25f * ((r0[2 * x] + r0[2 * x + 1]) + (r1[2 * x] + r1[2 * x + 1]));
}

}  // namespace

Image<float> intensityFromColor(const ColorInput& in, int threads) {
  Image<float> out(in.width, in.height);
  FirstFailure bad;
  forRows(threads, in.height, pixelCount(in.width, in.height), [&](int y0, int y1) {
    for (int y = y0; y < y1; ++y) {
      const int x = intensityRow(in, y, out.row(y));
      if (x >= 0) {
        bad.record(static_cast<long long>(y) * in.width + x);
        return;
      }
    }
  });
  if (bad.any()) {
    const long long i = bad.index.load();
    nonFiniteIntensity(i, in.width, out(static_cast<int>(i % in.width), static_cast<int>(i / in.width)));
  }
  return out;
}

Image<float> depthFromInput(const DepthInput& in, float min_depth, float max_depth, int threads) {
  Image<float> out(in.width, in.height);
  forRows(threads, in.height, pixelCount(in.width, in.height), [&](int y0, int y1) {
    for (int y = y0; y < y1; ++y) depthRow(in, y, min_depth, max_depth, out.row(y));
  });
  return out;
}

std::size_t halfFromInput(const ColorInput& color, const DepthInput& depth, float min_depth, float max_depth,
                          Image<float>& intensity, Image<float>& depth_out, int threads) {
  if (color.width != depth.width || color.height != depth.height)
    throw std::invalid_argument("halfFromInput: image and depth sizes differ");
  const int W = color.width, w = W / 2, h = color.height / 2;
  intensity.resize(w, h);
  depth_out.resize(w, h);
  FirstFailure bad;
  std::atomic<std::size_t> valid{0};
  forRows(threads, h, pixelCount(W, color.height), [&](int y0, int y1) {
    // Two full-resolution rows of each image at a time, converted as the full path does.
    std::vector<float> rows(4 * static_cast<std::size_t>(W));
    float* g0 = rows.data();
    float* g1 = g0 + W;
    float* z0 = g1 + W;
    float* z1 = z0 + W;
    std::size_t n = 0;
    for (int y = y0; y < y1; ++y) {
      for (int k = 0; k < 2; ++k) {
        const int x = intensityRow(color, 2 * y + k, k ? g1 : g0);
        if (x >= 0) {
          bad.record(static_cast<long long>(2 * y + k) * W + x);
          return;
        }
      }
      depthRow(depth, 2 * y, min_depth, max_depth, z0);
      depthRow(depth, 2 * y + 1, min_depth, max_depth, z1);
      downsampleIntensityRow(g0, g1, intensity.row(y), w);
      float* dz = depth_out.row(y);
      downsampleDepthRow(z0, z1, dz, w);
      for (int x = 0; x < w; ++x) n += (dz[x] == dz[x]) ? 1 : 0;
    }
    valid.fetch_add(n, std::memory_order_relaxed);
  });
  if (bad.any()) {
    // Report the pixel as the full path would (it converts the whole image first).
    const long long i = bad.index.load();
    const int x = static_cast<int>(i % W), y = static_cast<int>(i / W);
    float v;
    std::memcpy(&v, color.data + y * color.row_stride + x * color.pixel_stride, sizeof(v));
    nonFiniteIntensity(i, W, v);
  }
  return valid.load();
}

Image<float> undistortIntensity(const ImageView<const float>& raw, const UndistortMap& map, int threads) {
  checkPackedOfMapSize(raw, map, "undistortIntensity");
  Image<float> out(map.width, map.height);
  const FloatDepthSource none{nullptr, 0};
  forRows(threads, map.height, pixelCount(map.width, map.height),
          [&](int v0, int v1) { undistortRows(raw, none, map, &out, nullptr, v0, v1); });
  return out;
}

Image<float> undistortDepth(const ImageView<const float>& raw, const UndistortMap& map, int threads) {
  checkPackedOfMapSize(raw, map, "undistortDepth");
  Image<float> out(map.width, map.height);
  const FloatDepthSource src{raw.data, raw.stride};
  forRows(threads, map.height, pixelCount(map.width, map.height),
          [&](int v0, int v1) { undistortRows(raw, src, map, nullptr, &out, v0, v1); });
  return out;
}

std::size_t undistortFrame(const ImageView<const float>& raw_intensity, const DepthInput& raw_depth,
                           const UndistortMap& map, float min_depth, float max_depth, Image<float>& intensity,
                           Image<float>& depth, int threads) {
  checkPackedOfMapSize(raw_intensity, map, "undistortFrame");
  if (raw_depth.data == nullptr || raw_depth.width != map.width || raw_depth.height != map.height)
    throw std::invalid_argument("undistortFrame: expected raw depth of the map's size");
  intensity.resize(map.width, map.height);
  depth.resize(map.width, map.height);
  std::atomic<std::size_t> valid{0};
  auto run = [&](const auto& src) {
    forRows(threads, map.height, pixelCount(map.width, map.height), [&](int v0, int v1) {
      valid.fetch_add(undistortRows(raw_intensity, src, map, &intensity, &depth, v0, v1), std::memory_order_relaxed);
    });
  };
  const auto* bytes = static_cast<const std::uint8_t*>(raw_depth.data);
  const std::ptrdiff_t w = map.width;
  if (raw_depth.type == DepthInput::Type::Float32 && raw_depth.pixel_stride == 4 && raw_depth.row_stride == 4 * w) {
    run(Float32DepthSource{bytes, raw_depth.row_stride, min_depth, max_depth});
  } else {
    // uint16 (and strided) depth is converted first: the conversion vectorises and costs less
    // than converting each pixel four times inside the resampling, where it does not.
    const Image<float> z = depthFromInput(raw_depth, min_depth, max_depth, threads);
    run(FloatDepthSource{z.data(), w});
  }
  return valid.load();
}

std::size_t undistortToHalf(const ImageView<const float>& raw_intensity, const ImageView<const float>& raw_depth,
                            const UndistortMap& half_map, Image<float>& intensity, Image<float>& depth,
                            int threads) {
  for (const ImageView<const float>* raw : {&raw_intensity, &raw_depth})
    if (raw->stride != raw->width || raw->width / 2 != half_map.width || raw->height / 2 != half_map.height)
      throw std::invalid_argument("undistortToHalf: expected packed raw images of twice the map's size");
  const int w = half_map.width, h = half_map.height;
  intensity.resize(w, h);
  depth.resize(w, h);
  const std::ptrdiff_t stride = raw_intensity.stride;
  const float xmax = static_cast<float>(raw_intensity.width - 1) - 1e-3f;
  const float ymax = static_cast<float>(raw_intensity.height - 1) - 1e-3f;
  std::atomic<std::size_t> valid{0};
  forRows(threads, h, pixelCount(raw_intensity.width, raw_intensity.height), [&](int v0, int v1) {
    const kernels::UndistortHalfRowFn half8 = kUndistortHalfRow.get();
    // The last base whose 24-float windows in its row and the next lie inside the raw images.
    const std::ptrdiff_t window_end = stride * (static_cast<std::ptrdiff_t>(raw_intensity.height) - 1) - 24;
    std::size_t n = 0;
    for (int v = v0; v < v1; ++v) {
      const std::size_t row = static_cast<std::size_t>(v) * w;
      const std::int32_t* base = half_map.base.data() + row;
      const float* axs = half_map.ax.data() + row;
      const float* ays = half_map.ay.data() + row;
      float* di = intensity.row(v);
      float* dz = depth.row(v);
      for (int u = 0; u < w; ++u) {
        if (half8 && base[u] >= 0) {  // 8 pixels at a time while they stay inside (the same bits)
          u = half8(raw_intensity.data, raw_depth.data, stride, base, axs, ays, u, w, di, dz, &n, window_end);
          if (u == w) break;
        }
        const std::int32_t b = base[u];
        if (b < 0) {  // outside the raw image: its clamped border, and no depth
          di[u] = interpolateBilinear(raw_intensity, std::clamp(half_map.src_x[row + u], 0.f, xmax),
                                      std::clamp(half_map.src_y[row + u], 0.f, ymax));
          dz[u] = kNaN;
          continue;
        }
        const float ax = axs[u], ay = ays[u];
        const float* p = raw_intensity.data + b;
        const float top = p[0] + ax * (p[1] - p[0]);
        const float bot = p[stride] + ax * (p[stride + 1] - p[stride]);
        di[u] = top + ay * (bot - top);
        const float* q = raw_depth.data + b;
        const float s4[4] = {q[0], q[1], q[stride], q[stride + 1]};
        float zmin = std::numeric_limits<float>::infinity();
        for (float z : s4) zmin = z < zmin ? z : zmin;  // NaN compares false and is skipped
        const float limit = 1.03f * zmin;
        float sum = 0.f;
        int k = 0;
        for (float z : s4) {
          const bool take = z <= limit;
          sum += take ? z : 0.f;
          k += take ? 1 : 0;
        }
        dz[u] = k > 0 ? sum / static_cast<float>(k) : kNaN;
        n += k > 0 ? 1 : 0;
      }
    }
    valid.fetch_add(n, std::memory_order_relaxed);
  });
  return valid.load();
}

Image<float> smoothBinomial(const ImageView<const float>& in, int threads) {
  const int w = in.width, h = in.height;
  Image<float> tmp(w, h), out(w, h);
  const std::size_t n = pixelCount(w, h);
  forRows(threads, h, n, [&](int y0, int y1) {
    for (int y = y0; y < y1; ++y) {
      const float* r = in.row(y);
      float* t = tmp.row(y);
      t[0] = 0.75f * r[0] + 0.25f * r[std::min(1, w - 1)];
      for (int x = 1; x < w - 1; ++x) t[x] = 0.25f * (r[x - 1] + r[x + 1]) + 0.5f * r[x];
      if (w > 1) t[w - 1] = 0.75f * r[w - 1] + 0.25f * r[w - 2];
    }
  });
  forRows(threads, h, n, [&](int y0, int y1) {
    for (int y = y0; y < y1; ++y) {
      const float* up = tmp.row(std::max(y - 1, 0));
      const float* mid = tmp.row(y);
      const float* dn = tmp.row(std::min(y + 1, h - 1));
      float* o = out.row(y);
      for (int x = 0; x < w; ++x) o[x] = 0.25f * (up[x] + dn[x]) + 0.5f * mid[x];
    }
  });
  return out;
}

Image<float> downsampleIntensity(const ImageView<const float>& in, int threads) {
  const int w = in.width / 2, h = in.height / 2;
  Image<float> out(w, h);
  forRows(threads, h, pixelCount(in.width, in.height), [&](int y0, int y1) {
    for (int y = y0; y < y1; ++y) {
      downsampleIntensityRow(in.row(2 * y), in.row(2 * y + 1), out.row(y), w);
    }
  });
  return out;
}

namespace {

/// AVX2: 8 outputs per step with the scalar code's operations in its order (bit-identical).
const simd::Kernel<kernels::DownsampleDepthRowFn> kDownsampleDepthRow{
    nullptr, DENSEVO_AVX2_KERNEL(kernels::avx2::downsampleDepthRow)};

/// One output row of downsampleDepth from input rows r0, r1. Restrict pointers and selects
/// only, so that the loop vectorises.
void downsampleDepthRow(const float* __restrict r0, const float* __restrict r1, float* __restrict dst, int w) {
  int x = 0;
  if (const kernels::DownsampleDepthRowFn depth8 = kDownsampleDepthRow.get()) x = depth8(r0, r1, dst, w);
  for (; x < w; ++x) {
    const float s0 = r0[2 * x], s1 = r0[2 * x + 1], s2 = r1[2 * x], s3 = r1[2 * x + 1];
    float zmin = std::numeric_limits<float>::infinity();
    // NaN compares false and is skipped.
    zmin = s0 < zmin ? s0 : zmin;
    zmin = s1 < zmin ? s1 : zmin;
    zmin = s2 < zmin ? s2 : zmin;
    zmin = s3 < zmin ? s3 : zmin;
    const float limit = 1.03f * zmin;
    const bool t0 = s0 <= limit, t1 = s1 <= limit, t2 = s2 <= limit, t3 = s3 <= limit;
    const float sum = (((t0 ? s0 : 0.f) + (t1 ? s1 : 0.f)) + (t2 ? s2 : 0.f)) + (t3 ? s3 : 0.f);
    const int n = static_cast<int>(t0) + static_cast<int>(t1) + static_cast<int>(t2) + static_cast<int>(t3);
    dst[x] = n > 0 ? sum / static_cast<float>(n) : kNaN;
  }
}

}  // namespace

Image<float> downsampleDepth(const ImageView<const float>& in, int threads) {
  const int w = in.width / 2, h = in.height / 2;
  Image<float> out(w, h);
  forRows(threads, h, pixelCount(in.width, in.height), [&](int y0, int y1) {
    for (int y = y0; y < y1; ++y) {
      const float* r0 = in.row(2 * y);
      const float* r1 = in.row(2 * y + 1);
      downsampleDepthRow(r0, r1, out.row(y), w);
    }
  });
  return out;
}

namespace {

/// Interior texels [x, w - 1) of a row of valueAndGradient: (value, d/du, d/dv, 0), 4 floats
/// per pixel, from the row r and its upper and lower neighbours.
void gradientRow(const float* __restrict r, const float* __restrict up, const float* __restrict dn, int x, int w,
                 float* __restrict dst) {
  for (; x < w - 1; ++x) {
    dst[4 * x] = r[x];
    dst[4 * x + 1] = 0.5f * (r[x + 1] - r[x - 1]);
    dst[4 * x + 2] = 0.5f * (dn[x] - up[x]);
    dst[4 * x + 3] = 0.f;
  }
}

}  // namespace

Image<Texel4> valueAndGradient(const ImageView<const float>& in, int threads) {
  const int w = in.width, h = in.height;
  Image<Texel4> out(w, h);
  forRows(threads, h, pixelCount(w, h), [&](int y0, int y1) {
    for (int y = y0; y < y1; ++y) {
      const float* r = in.row(y);
      Texel4* dst = out.row(y);
      if (y == 0 || y == h - 1) {  // border row: zero gradient
        for (int x = 0; x < w; ++x) dst[x] = Texel4{{r[x], 0.f, 0.f, 0.f}};
        continue;
      }
      const float* up = in.row(y - 1);
      const float* dn = in.row(y + 1);
      dst[0] = Texel4{{r[0], 0.f, 0.f, 0.f}};
      // The interior without a per-pixel border test, so that it vectorises.
      float* texels = reinterpret_cast<float*>(dst);
      int x = 1;
      if (const kernels::GradientRowFn gradient8 = kGradientRow.get()) x = gradient8(r, up, dn, w, texels);
      gradientRow(r, up, dn, x, w, texels);
      if (w > 1) dst[w - 1] = Texel4{{r[w - 1], 0.f, 0.f, 0.f}};
    }
  });
  return out;
}

std::size_t countValid(const ImageView<const float>& in, int threads) {
  std::atomic<std::size_t> valid{0};
  forRows(threads, in.height, in.size(), [&](int y0, int y1) {
    std::size_t n = 0;
    for (int y = y0; y < y1; ++y) {
      const float* r = in.row(y);
      for (int x = 0; x < in.width; ++x) n += (r[x] == r[x]) ? 1 : 0;
    }
    valid.fetch_add(n, std::memory_order_relaxed);
  });
  return valid.load();
}

}  // namespace densevo
