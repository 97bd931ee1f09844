/// @file depth_check.cpp
/// The depth check of the odometry (see depth_check.hpp).
#include "densevo/odometry/depth_check.hpp"

#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace densevo {

DepthAgreement depthAgreement(const RgbdFrame& reference, const RgbdFrame& current, const Eigen::Matrix4d& T_cur_ref,
                              int level, double tolerance, double tolerance_abs) {
  if (reference.width() != current.width() || reference.height() != current.height())
    throw std::invalid_argument("depth_agreement: the frames differ in size");
  if (level < 0 || level >= reference.maxLevels() || level >= current.maxLevels())
    throw std::invalid_argument("depth_agreement: level " + std::to_string(level) + " does not exist");
  const PinholeCamera cam = reference.camera().atLevel(level);
  const Image<float>& z_ref = reference.depth(level);
  const Image<float>& z_cur = current.depth(level);
  const int w = z_ref.width(), h = z_ref.height();
  const Eigen::Matrix3d R = T_cur_ref.topLeftCorner<3, 3>();
  const Eigen::Vector3d t = T_cur_ref.topRightCorner<3, 1>();
  const double fx = cam.fx(), fy = cam.fy(), cx = cam.cx(), cy = cam.cy();
  std::size_t compared = 0, agree = 0;
  for (int v = 0; v < h; ++v) {
    const float* row = z_ref.row(v);
    for (int u = 0; u < w; ++u) {
      const double z = row[u];
      if (!std::isfinite(z)) continue;
      const double px = (u - cx) / fx * z, py = (v - cy) / fy * z;
      const double qx = R(0, 0) * px + R(0, 1) * py + R(0, 2) * z + t(0);
      const double qy = R(1, 0) * px + R(1, 1) * py + R(1, 2) * z + t(1);
      const double qz = R(2, 0) * px + R(2, 1) * py + R(2, 2) * z + t(2);
      if (!(qz > 1e-6)) continue;
      const double uq = std::nearbyint(fx * qx / qz + cx), vq = std::nearbyint(fy * qy / qz + cy);
      if (!(uq >= 0 && uq <= w - 1 && vq >= 0 && vq <= h - 1)) continue;
      const double measured = z_cur.row(static_cast<int>(vq))[static_cast<int>(uq)];
      if (!std::isfinite(measured)) continue;
      ++compared;
      agree += std::abs(qz - measured) <= tolerance_abs + tolerance * qz;
    }
  }
  DepthAgreement out;
  out.compared = compared;
  out.share = compared ? static_cast<double>(agree) / static_cast<double>(compared)
                       : std::numeric_limits<double>::quiet_NaN();
  return out;
}

}  // namespace densevo
