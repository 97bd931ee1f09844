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
#include <string>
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

/// How the pixels of a reference level that carry intensity information are chosen.
enum class SelectionRule {
  /// |grad I| >= min_gradient: a fixed threshold, in intensity units per pixel of the level.
  Threshold,
  /// Thresholds relative to the level's own gradient statistics, per block (see
  /// selectReferencePoints): invariant to a global gain and offset of the intensity, spread over
  /// the image, at most `density` of the level's pixels.
  Adaptive,
};
const char* toString(SelectionRule r);
/// "threshold" or "adaptive"; throws std::invalid_argument naming `selection`.
SelectionRule parseSelectionRule(const std::string& s);

/// Which pixels of a reference level carry information (see RgbdFrame::referencePoints).
struct SelectionParams {
  float min_gradient = 0.f;  ///< Threshold: minimum |grad I| (intensity units per pixel of that level)
  bool depth_term = false;   ///< also keep pixels whose depth gradient is defined (geometric residual)
  SelectionRule rule = SelectionRule::Threshold;
  int block = 32;            ///< Adaptive: block side, pixels of the level (>= 2)
  float block_factor = 1.f;  ///< Adaptive: weight of the block's median |grad I| in its threshold (>= 0)
  float floor = 0.5f;        ///< Adaptive: weight of the level's mean |grad I| in every threshold (> 0)
  float density = 1.f;       ///< Adaptive: at most about this fraction of each block's pixels, (0, 1]
  /// Throws std::invalid_argument naming the field outside its range.
  void validate() const;
  bool operator==(const SelectionParams& o) const {
    return min_gradient == o.min_gradient && depth_term == o.depth_term && rule == o.rule && block == o.block &&
           block_factor == o.block_factor && floor == o.floor && density == o.density;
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

/// The reference points of one level (what RgbdFrame::referencePoints keeps), in raster order
/// whatever the thread count: pixels inside the one-pixel border with valid depth whose
/// intensity gradient g = |grad I| (central differences) passes the rule, with depth_term also
/// every pixel of even (u, v) whose depth gradient is defined. I, Z and cam must have the same size.
///
/// Threshold: g >= min_gradient.
///
/// Adaptive (after the region-adaptive thresholds of DSO, Engel, Koltun, Cremers, TPAMI 2018,
/// Sec. 3.2, made relative): the interior is cut into blocks of `block` x `block` pixels. With
/// m_b the median of g in block b and s the mean of g over the level (both over the pixels of
/// even (u, v) with valid depth), block b keeps the pixels with
///     g >= t_b = block_factor * m_b + floor * s,   and g > 0.
/// Every threshold is proportional to the image's gradients, so a gain a > 0 and an offset of
/// the intensity (I -> a I + c) select about the same pixels (exactly the same when a is a
/// power of two), and every block with texture keeps its strongest pixels, not only the
/// image's strongest edges. The point budget is per block: with density < 1, t_b is raised to
/// the k-th largest g of the block's sample, k = density times its size, so that about
/// `density` of every block's pixels at most, and hence of the level's, are kept, spread like
/// the texture. Medians and quantiles are read from histograms of g^2 in quarter octaves,
/// interpolated linearly inside the bin (deterministic; a sort of every block would cost ten
/// times the rest of the selection).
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
  /// Selected reference points of level `level` (selectReferencePoints): valid depth, inside
  /// the one-pixel border, and |grad I| passing params' rule; with depth_term also every pixel
  /// of even (u, v) whose depth gradient is defined (geometric information only).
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
