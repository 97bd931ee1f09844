/// @file image.hpp
/// Owning images, non-owning views and bilinear interpolation with gradient.
///
/// Pixel convention: integer coordinates (u, v) are pixel centres; u runs along a row (x, to the
/// right), v down the columns (y). A continuous coordinate (u, v) lies inside the image when
/// 0 <= u <= width-1 and 0 <= v <= height-1.
#pragma once

#include "densevo/parallel/buffer_cache.hpp"

#include <Eigen/Core>

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <new>
#include <stdexcept>
#include <type_traits>
#include <string>
#include <utility>
#include <vector>

namespace densevo {

/// Non-owning view of a row-major image with an element stride per row.
/// Pyramid levels and numpy arrays are exposed through views; the view does not keep the
/// memory alive, so it must not outlive the image it looks at.
template <class T>
struct ImageView {
  T* data = nullptr;
  int width = 0;
  int height = 0;
  std::ptrdiff_t stride = 0;  ///< elements (not bytes) between the starts of two rows

  ImageView() = default;
  ImageView(T* d, int w, int h, std::ptrdiff_t s) : data(d), width(w), height(h), stride(s) {}
  /// Views of const elements from views of mutable ones.
  template <class U, class = std::enable_if_t<std::is_same_v<const U, T>>>
  ImageView(const ImageView<U>& o) : data(o.data), width(o.width), height(o.height), stride(o.stride) {}

  T* row(int y) const { return data + static_cast<std::ptrdiff_t>(y) * stride; }
  T& operator()(int x, int y) const { return row(y)[x]; }
  bool empty() const { return data == nullptr || width <= 0 || height <= 0; }
  std::size_t size() const { return static_cast<std::size_t>(width) * static_cast<std::size_t>(height); }
  /// True when (x, y) (continuous) allows a bilinear lookup of the 2x2 neighbourhood.
  bool inBilinear(float x, float y) const {
    return x >= 0.f && y >= 0.f && x < static_cast<float>(width - 1) && y < static_cast<float>(height - 1);
  }
};

/// Allocator of pixel buffers: it default-initialises (leaves trivially constructible pixels
/// uninitialised), since every image is written completely right after it is made and
/// zero-filling megabytes per frame first would be wasted work, and it takes its memory from
/// the buffer cache (buffer_cache.hpp), aligned to 64 bytes.
template <class T>
struct DefaultInitAllocator {
  using value_type = T;
  template <class U>
  struct rebind {
    using other = DefaultInitAllocator<U>;
  };
  DefaultInitAllocator() = default;
  template <class U>
  DefaultInitAllocator(const DefaultInitAllocator<U>&) noexcept {}
  T* allocate(std::size_t n) {
    if (n > static_cast<std::size_t>(-1) / sizeof(T)) throw std::bad_alloc();
    return static_cast<T*>(allocateBuffer(n * sizeof(T)));
  }
  void deallocate(T* p, std::size_t) noexcept { releaseBuffer(p); }
  template <class U>
  void construct(U* p) noexcept(std::is_nothrow_default_constructible<U>::value) {
    ::new (static_cast<void*>(p)) U;
  }
  template <class U, class... Args>
  void construct(U* p, Args&&... args) {
    ::new (static_cast<void*>(p)) U(std::forward<Args>(args)...);
  }
  template <class U>
  bool operator==(const DefaultInitAllocator<U>&) const noexcept { return true; }
  template <class U>
  bool operator!=(const DefaultInitAllocator<U>&) const noexcept { return false; }
};

/// Owning, move-only image with rows packed contiguously (stride == width), aligned for SIMD.
/// A new or resized image is uninitialised unless a fill value is given.
template <class T>
class Image {
 public:
  Image() = default;
  Image(int w, int h) { resize(w, h); }
  Image(int w, int h, const T& value) {
    resize(w, h);
    fill(value);
  }
  Image(Image&&) noexcept = default;
  Image& operator=(Image&&) noexcept = default;
  Image(const Image&) = delete;
  Image& operator=(const Image&) = delete;

  /// Explicit deep copy (copies are never implicit: images are large).
  Image clone() const {
    Image out(width_, height_);
    out.data_ = data_;
    return out;
  }

  void resize(int w, int h) {
    if (w < 0 || h < 0) throw std::invalid_argument("Image::resize: negative size");
    width_ = w;
    height_ = h;
    data_.resize(static_cast<std::size_t>(w) * static_cast<std::size_t>(h));
  }
  void fill(const T& value) { std::fill(data_.begin(), data_.end(), value); }

  int width() const { return width_; }
  int height() const { return height_; }
  std::size_t size() const { return data_.size(); }
  bool empty() const { return data_.empty(); }
  T* data() { return data_.data(); }
  const T* data() const { return data_.data(); }
  T* row(int y) { return data_.data() + static_cast<std::size_t>(y) * width_; }
  const T* row(int y) const { return data_.data() + static_cast<std::size_t>(y) * width_; }
  T& operator()(int x, int y) { return row(y)[x]; }
  const T& operator()(int x, int y) const { return row(y)[x]; }

  ImageView<T> view() { return {data_.data(), width_, height_, width_}; }
  ImageView<const T> view() const { return {data_.data(), width_, height_, width_}; }

 private:
  std::vector<T, DefaultInitAllocator<T>> data_;
  int width_ = 0;
  int height_ = 0;
};

/// Bilinear interpolation of a scalar image at continuous (x, y).
/// Precondition: img.inBilinear(x, y). NaN samples propagate, which is how missing depth
/// invalidates any lookup that touches it.
inline float interpolateBilinear(const ImageView<const float>& img, float x, float y) {
  const int x0 = static_cast<int>(x);
  const int y0 = static_cast<int>(y);
  const float ax = x - static_cast<float>(x0);
  const float ay = y - static_cast<float>(y0);
  const float* r0 = img.row(y0) + x0;
  const float* r1 = r0 + img.stride;
  const float top = r0[0] + ax * (r0[1] - r0[0]);
  const float bot = r1[0] + ax * (r1[1] - r1[0]);
  return top + ay * (bot - top);
}

/// Bilinear interpolation together with the exact derivatives of the interpolant,
/// d/dx and d/dy (piecewise constant across cells; used in tests and where the exact
/// derivative of the lookup itself is wanted). Precondition: img.inBilinear(x, y).
inline float interpolateBilinearWithGradient(const ImageView<const float>& img, float x, float y,
                                             float* dx, float* dy) {
  const int x0 = static_cast<int>(x);
  const int y0 = static_cast<int>(y);
  const float ax = x - static_cast<float>(x0);
  const float ay = y - static_cast<float>(y0);
  const float* r0 = img.row(y0) + x0;
  const float* r1 = r0 + img.stride;
  const float top = r0[0] + ax * (r0[1] - r0[0]);
  const float bot = r1[0] + ax * (r1[1] - r1[0]);
  if (dx) *dx = (1.f - ay) * (r0[1] - r0[0]) + ay * (r1[1] - r1[0]);
  if (dy) *dy = bot - top;
  return top + ay * (bot - top);
}

/// Four interleaved channels per pixel, e.g. (I, dI/dx, dI/dy, 0): one bilinear lookup
/// interpolates all four with the same weights, which maps onto one SIMD register.
struct alignas(16) Texel4 {
  float c[4];
};

/// Bilinear lookup of all four channels. Precondition: img.inBilinear(x, y).
inline void interpolateBilinear4(const ImageView<const Texel4>& img, float x, float y, float out[4]) {
  const int x0 = static_cast<int>(x);
  const int y0 = static_cast<int>(y);
  const float ax = x - static_cast<float>(x0);
  const float ay = y - static_cast<float>(y0);
  const Texel4* r0 = img.row(y0) + x0;
  const Texel4* r1 = r0 + img.stride;
  const float w00 = (1.f - ax) * (1.f - ay), w01 = ax * (1.f - ay);
  const float w10 = (1.f - ax) * ay, w11 = ax * ay;
  for (int k = 0; k < 4; ++k)
    out[k] = w00 * r0[0].c[k] + w01 * r0[1].c[k] + w10 * r1[0].c[k] + w11 * r1[1].c[k];
}

}  // namespace densevo
