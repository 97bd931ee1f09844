/// @file pyramid.hpp
/// Image conversions and pyramid operations: intensity from colour, depth from raw data,
/// undistortion, 2x2 downsampling and image gradients.
///
/// Every function takes a trailing thread count: rows are split into contiguous ranges that
/// are processed on the calling thread's pool (densevo::parallelRanges); 1 runs serially. Each
/// output pixel is computed by the same code whatever the split, so the result does not depend
/// on the thread count, bit for bit. Small images run serially (handing out the work would
/// cost more than it saves).
#pragma once

#include "densevo/camera/pinhole.hpp"
#include "densevo/image/image.hpp"

#include <cstddef>
#include <cstdint>

namespace densevo {

/// A strided image in caller memory (e.g. a numpy array, read without copying): 8-bit with
/// 1 channel (gray) or 3 channels (RGB), or float32 gray intensity in [0, 1]. Strides are in
/// bytes.
struct ColorInput {
  enum class Type { UInt8, Float32 };
  Type type = Type::UInt8;
  const std::uint8_t* data = nullptr;
  int width = 0, height = 0, channels = 1;
  std::ptrdiff_t row_stride = 0, pixel_stride = 1, channel_stride = 1;
};

/// A strided depth image in caller memory: uint16 scaled by `scale` (value / scale = metres)
/// or float32 metres. Strides are in bytes.
struct DepthInput {
  enum class Type { UInt16, Float32 };
  const void* data = nullptr;
  Type type = Type::UInt16;
  int width = 0, height = 0;
  std::ptrdiff_t row_stride = 0, pixel_stride = 2;
  double scale = 5000.0;
};

/// Intensity in [0, 1] from gray or RGB. RGB uses the ITU-R BT.601 luma weights
/// Y = 0.299 R + 0.587 G + 0.114 B on the (gamma-encoded) 8-bit values, the same weights as
/// OpenCV's RGB2GRAY, so images compare like for like with that peer.
Image<float> intensityFromColor(const ColorInput& in, int threads = 1);

/// Depth in metres; missing depth (raw 0, NaN, non-finite, or outside [min_depth, max_depth])
/// becomes NaN, which is how every later stage recognises it.
Image<float> depthFromInput(const DepthInput& in, float min_depth, float max_depth, int threads = 1);

/// Pyramid level 1 straight from undistorted full-resolution input, for frames that are never
/// used at full resolution: bit for bit
///   intensity = downsampleIntensity(intensityFromColor(color)),
///   depth = downsampleDepth(depthFromInput(depth, min_depth, max_depth)),
/// without writing level 0. Returns the number of valid depths of `depth_out`. Throws
/// std::invalid_argument as intensityFromColor.
std::size_t halfFromInput(const ColorInput& color, const DepthInput& depth, float min_depth, float max_depth,
                          Image<float>& intensity, Image<float>& depth_out, int threads = 1);

/// Resamples a raw (distorted) intensity image into the undistorted camera: bilinear,
/// coordinates outside the raw image are clamped to its border.
Image<float> undistortIntensity(const ImageView<const float>& raw, const UndistortMap& map, int threads = 1);
/// Resamples raw depth into the undistorted camera without mixing valid and missing depth or
/// depths across a discontinuity: bilinear only when all four neighbours are valid and agree
/// within 2 % of the nearest, otherwise the nearest raw pixel; outside the raw image -> NaN.
Image<float> undistortDepth(const ImageView<const float>& raw, const UndistortMap& map, int threads = 1);

/// Both undistortions of one frame in a single pass over the map (read once instead of twice):
/// bit for bit the same as
///   intensity = undistortIntensity(raw_intensity, map),
///   depth = undistortDepth(depthFromInput(raw_depth, min_depth, max_depth).view(), map).
/// Packed float32 depth is range-checked on the fly without an intermediate image; uint16 and
/// strided depth are converted first (that conversion vectorises, the per-neighbour one inside
/// the resampling did not and was slower). Returns the number of pixels of `depth` with valid (non-NaN) depth. Throws
/// std::invalid_argument as undistortIntensity when the sizes differ from the map's.
std::size_t undistortFrame(const ImageView<const float>& raw_intensity, const DepthInput& raw_depth,
                           const UndistortMap& map, float min_depth, float max_depth, Image<float>& intensity,
                           Image<float>& depth, int threads = 1);

/// Pyramid level 1 straight from the raw full-resolution images, for frames that are never used
/// at full resolution: `half_map` is PinholeCamera::halfResolutionMap(), whose samples are
/// the centres of the level-1 pixels, each the centre of a 2x2 block of undistorted
/// full-resolution pixels. Intensity: the bilinear sample of the raw intensity there (the mean
/// of the four raw pixels around it when it falls between them, like the 2x2 mean of
/// downsampleIntensity). Depth: of the four raw pixels around it, the mean of the valid ones
/// within 3 % of the nearest (the rule of downsampleDepth), NaN when none is valid or the
/// sample lies outside the raw image. raw_depth is depth in metres (depthFromInput). A quarter
/// of the lookups of undistorting at full resolution and downsampling. Returns the number of
/// valid depths. Throws std::invalid_argument unless both raw images are packed and twice the
/// map's size (floor).
std::size_t undistortToHalf(const ImageView<const float>& raw_intensity, const ImageView<const float>& raw_depth,
                            const UndistortMap& half_map, Image<float>& intensity, Image<float>& depth,
                            int threads = 1);

/// Separable binomial [1 2 1]/4 smoothing (a Gaussian of sigma ~0.7 px), border pixels
/// replicated. Pre-smoothing the intensity removes most of the sub-pixel bias of bilinear
/// interpolation: a sampled-and-interpolated image is otherwise sharper at pixel centres than
/// between them, which pulls direct alignment towards integer shifts.
Image<float> smoothBinomial(const ImageView<const float>& in, int threads = 1);

/// Intensity level l+1 from level l: mean of each 2x2 block (size w/2 x h/2, floor).
Image<float> downsampleIntensity(const ImageView<const float>& in, int threads = 1);
/// Depth level l+1 from level l: mean of the valid depths of each 2x2 block that lie within
/// 3 % of the block's nearest valid depth (never averages valid with missing depth, nor
/// foreground with background); NaN when the block has no valid depth.
Image<float> downsampleDepth(const ImageView<const float>& in, int threads = 1);

/// (value, d/dx, d/dy, 0) per pixel with central differences (half the difference of the two
/// neighbours); the one-pixel border gets zero gradient. NaN values propagate into the
/// gradients of their neighbours, so a depth gradient is only finite where both neighbours
/// along each axis are valid.
Image<Texel4> valueAndGradient(const ImageView<const float>& in, int threads = 1);

/// Number of non-NaN pixels of `in` (e.g. valid depths).
std::size_t countValid(const ImageView<const float>& in, int threads = 1);

}  // namespace densevo
