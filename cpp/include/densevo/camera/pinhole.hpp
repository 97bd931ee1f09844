/// @file pinhole.hpp
/// Pinhole camera with optional Brown-Conrady lens distortion (the model TUM publishes for its
/// freiburg1/2 cameras and OpenCV uses: k1, k2, p1, p2, k3), scaled per pyramid level.
///
/// Pixel-centre convention: integer pixel coordinates are pixel centres. Pyramid level l is made
/// by averaging 2x2 blocks, so the centre of level-l pixel u_l lies at level-0 coordinate
/// u_0 = 2^l u_l + (2^l - 1)/2. Hence at level l:
///   f_l = f / 2^l,   c_l = (c + 0.5) / 2^l - 0.5,   width_l = width >> l.
#pragma once

#include <Eigen/Core>

#include <cstdint>
#include <memory>
#include <vector>

namespace densevo {

/// Brown-Conrady distortion coefficients (radial k1, k2, k3; tangential p1, p2), applied to
/// normalised coordinates (x, y) = ((u - cx)/fx, (v - cy)/fy) of the undistorted image:
///   r^2 = x^2 + y^2,  s = 1 + k1 r^2 + k2 r^4 + k3 r^6
///   x_d = x s + 2 p1 x y + p2 (r^2 + 2 x^2),  y_d = y s + p1 (r^2 + 2 y^2) + 2 p2 x y.
struct Distortion {
  double k1 = 0, k2 = 0, p1 = 0, p2 = 0, k3 = 0;
  bool isZero() const { return k1 == 0 && k2 == 0 && p1 == 0 && p2 == 0 && k3 == 0; }
  /// Distorts normalised coordinates (forward model above).
  Eigen::Vector2d distort(const Eigen::Vector2d& xy) const;
};

/// Where each pixel of the undistorted image is found in the raw (distorted) image.
struct UndistortMap {
  int width = 0, height = 0;
  std::vector<float> src_x, src_y;  ///< raw-image coordinates, row-major, one per output pixel
  /// The same as a bilinear lookup, precomputed: index of the top-left raw pixel (-1 when the
  /// 2x2 neighbourhood leaves the raw image) and the fractional offsets.
  std::vector<std::int32_t> base;
  std::vector<float> ax, ay;
};

/// Pinhole intrinsics of one image size. A value type; the undistortion map (if any) is built
/// once on construction and shared between copies.
class PinholeCamera {
 public:
  /// Throws std::invalid_argument naming the argument when a value is not finite, a focal
  /// length is not positive, or a size is not positive.
  PinholeCamera(double fx, double fy, double cx, double cy, int width, int height,
                const Distortion& distortion = Distortion());

  double fx() const { return fx_; }
  double fy() const { return fy_; }
  double cx() const { return cx_; }
  double cy() const { return cy_; }
  int width() const { return width_; }
  int height() const { return height_; }
  const Distortion& distortion() const { return distortion_; }
  bool hasDistortion() const { return !distortion_.isZero(); }
  /// The map from undistorted to raw pixels; nullptr without distortion.
  const UndistortMap* undistortMap() const { return map_.get(); }
  /// The map from the pixels of the undistorted half-resolution image (pyramid level 1, size
  /// (width/2) x (height/2)) to the raw full-resolution image: the centre of level-1 pixel
  /// (u, v) is the full-resolution point (2u + 1/2, 2v + 1/2). nullptr without distortion.
  const UndistortMap* halfResolutionMap() const { return half_map_.get(); }

  Eigen::Matrix3d K() const;
  /// The same intrinsics without distortion (the camera of the undistorted images).
  PinholeCamera undistorted() const;
  /// Intrinsics of pyramid level `level` (0 = this size) of the undistorted images.
  PinholeCamera atLevel(int level) const;

  /// Projects a point of the camera frame. Returns false (and leaves outputs untouched) when
  /// z <= 0. Optionally fills d(uv)/d(p).
  template <class S>
  bool project(const Eigen::Matrix<S, 3, 1>& p, Eigen::Matrix<S, 2, 1>* uv,
               Eigen::Matrix<S, 2, 3>* d_uv_d_p = nullptr) const {
    if (!(p.z() > S(0))) return false;
    const S iz = S(1) / p.z();
    const S fx = S(fx_), fy = S(fy_);
    if (uv) *uv << fx * p.x() * iz + S(cx_), fy * p.y() * iz + S(cy_);
    if (d_uv_d_p) {
      *d_uv_d_p << fx * iz, S(0), -fx * p.x() * iz * iz,  //
          S(0), fy * iz, -fy * p.y() * iz * iz;
    }
    return true;
  }
  /// Back-projects pixel (u, v) at depth z (along the optical axis).
  Eigen::Vector3d unproject(double u, double v, double z) const {
    return {(u - cx_) / fx_ * z, (v - cy_) / fy_ * z, z};
  }

 private:
  double fx_, fy_, cx_, cy_;
  int width_, height_;
  Distortion distortion_;
  std::shared_ptr<const UndistortMap> map_;
  std::shared_ptr<const UndistortMap> half_map_;
};

}  // namespace densevo
