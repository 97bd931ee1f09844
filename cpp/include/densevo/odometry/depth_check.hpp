/// @file depth_check.hpp
/// The depth check of the odometry: does an estimated motion explain the current frame's depth?
/// The photometric consistency test of an alignment can be met by chance (low-contrast views
/// agree within the inlier threshold for most pixels); the current frame's depth, which the
/// photometric cost does not use, is an independent witness. python/densevo/depth_check.py
/// documents the measured shares that separate correct from wrong motions.
#pragma once

#include "densevo/odometry/frame.hpp"

#include <Eigen/Core>

#include <cstddef>

namespace densevo {

/// The result of depthAgreement: the share of the compared points whose predicted depth agrees
/// with the measured one (NaN when none is compared), and how many were compared.
struct DepthAgreement {
  double share = 0;
  std::size_t compared = 0;
};

/// Every pixel of `reference` with valid depth at pyramid `level` is back-projected, moved into
/// the current camera by T_cur_ref (a 4x4 transform used as given: rotation block and
/// translation) and projected to the nearest pixel (rounding half to even).
/// A point is compared when it lands in front of the camera (z > 1e-6), inside the image, on a
/// pixel of `current` with valid depth; it agrees when its predicted depth z is within
/// tolerance_abs + tolerance z of the measured one. In double precision, with the frames'
/// camera at that level. Throws std::invalid_argument when the frames differ in size or the
/// level does not exist.
DepthAgreement depthAgreement(const RgbdFrame& reference, const RgbdFrame& current, const Eigen::Matrix4d& T_cur_ref,
                              int level,
                              double tolerance, double tolerance_abs);

}  // namespace densevo
