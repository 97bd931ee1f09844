/// @file frame.hpp
/// An RGB-D frame: undistorted intensity and depth at full resolution, and a pyramid, gradient
/// images and reference point sets built on first use and kept, so a frame that is tracked as
/// the current frame and then becomes the next reference is never processed twice.
#pragma once

#include "densevo/camera/pinhole.hpp"
#include "densevo/image/image.hpp"
#include "densevo/image/pyramid.hpp"

#include <cstdint>
#include <memory>
#include <mutex>
#include <vector>

namespace densevo {

/// Depth validity range in metres (depth outside it counts as missing), pre-smoothing and
/// the number of threads that prepare the frame.
struct FrameOptions {
  float min_depth = 0.1f;
  float max_depth = 10.0f;
  /// Binomial pre-smoothing of the full-resolution intensity (see smoothBinomial).
  bool smooth = false;
  /// The finest pyramid level the frame will be used at (AlignOptions::finest_level). With
  /// finest_level >= 1, level 1 is made straight from the input and level 0 is never built
  /// (asking for it throws): resampled through the level-1 undistortion map with a distorted
  /// camera (undistortToHalf), the 2x2 means of the converted input otherwise (halfFromInput,
  /// bit for bit the full path's level 1; not with `smooth`).
  int finest_level = 0;
  /// Threads (calling thread included, 1..256) of the conversion, undistortion and the lazily
  /// built levels, gradients and reference points. Results do not depend on it, bit for bit.
  int threads = 1;
  void validate() const;
};

/// Which pixels of a reference level carry information (see RgbdFrame::referencePoints).
struct SelectionParams {
  float min_gradient = 0.f;  ///< minimum |grad I| (intensity units per pixel of that level)
  bool depth_term = false;   ///< also keep pixels whose depth gradient is defined (geometric residual)
  bool operator==(const SelectionParams& o) const {
    return min_gradient == o.min_gradient && depth_term == o.depth_term;
  }
};

/// Reference data of one pyramid level, structure of arrays: the back-projected point
/// p_ref = Z K^-1 [u v 1]^T and the intensity of every selected pixel, in raster order.
struct ReferencePoints {
  /// Arrays whose elements are not zero-filled on resize: selection sizes them exactly and then
  /// writes every element.
  template <class T>
  using Array = std::vector<T, DefaultInitAllocator<T>>;
  Array<float> x, y, z, intensity;
  Array<std::int32_t> u, v;  ///< pixel of each point (for diagnostics and correlation)
  std::size_t size() const { return z.size(); }
};

/// The reference points of one level (what RgbdFrame::referencePoints keeps): pixels inside
/// the one-pixel border with valid depth and |grad I| >= min_gradient (central differences),
/// with depth_term also every pixel of even (u, v) whose depth gradient is defined, in raster
/// order whatever the thread count. I, Z and cam must have the same size.
ReferencePoints selectReferencePoints(const ImageView<const float>& I, const ImageView<const float>& Z,
                                      const PinholeCamera& cam, const SelectionParams& params, int threads = 1);

class RgbdFrame {
 public:
  /// Converts and undistorts the inputs. Throws std::invalid_argument when the image and depth
  /// sizes differ from each other or from the camera, or an input is malformed.
  RgbdFrame(const PinholeCamera& camera, const ColorInput& color, const DepthInput& depth,
            const FrameOptions& options = FrameOptions());
  ~RgbdFrame();
  RgbdFrame(const RgbdFrame&) = delete;
  RgbdFrame& operator=(const RgbdFrame&) = delete;

  /// The camera as given (possibly with distortion).
  const PinholeCamera& camera() const { return camera_; }
  /// The camera of pyramid level `level` of the undistorted images.
  PinholeCamera levelCamera(int level) const { return camera_.atLevel(level); }
  int width() const { return camera_.width(); }
  int height() const { return camera_.height(); }
  const FrameOptions& options() const { return options_; }
  /// Levels this frame's size allows (every level at least 8x8 pixels).
  int maxLevels() const;

  /// Intensity in [0, 1] of level `level` (built on first use).
  const Image<float>& intensity(int level) const;
  /// Depth in metres (NaN = missing) of level `level`.
  const Image<float>& depth(int level) const;
  /// (I, dI/dx, dI/dy, 0) of level `level`: what the current frame is sampled from.
  const Image<Texel4>& intensityGradient(int level) const;
  /// (Z, dZ/dx, dZ/dy, 0) of level `level`, NaN where depth or its gradient is missing.
  const Image<Texel4>& depthGradient(int level) const;
  /// Selected reference points of level `level`: valid depth, inside the one-pixel border,
  /// and |grad I| >= min_gradient; with depth_term also every pixel of even (u, v) whose depth
  /// gradient is defined (geometric information only).
  const ReferencePoints& referencePoints(int level, const SelectionParams& params) const;
  /// Fraction of pixels with valid depth at full resolution (at level 1 when level 0 is not built).
  float validDepthRatio() const { return valid_depth_ratio_; }

 private:
  struct Level;
  Level& level(int l) const;  // builds up to l; caller holds mutex_

  PinholeCamera camera_;
  FrameOptions options_;
  float valid_depth_ratio_ = 0.f;
  mutable std::mutex mutex_;
  mutable std::vector<std::unique_ptr<Level>> levels_;
};

}  // namespace densevo
