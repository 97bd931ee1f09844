#include "densevo/camera/pinhole.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

namespace densevo {

Eigen::Vector2d Distortion::distort(const Eigen::Vector2d& xy) const {
  const double x = xy.x(), y = xy.y();
  const double r2 = x * x + y * y;
  const double s = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
  return {x * s + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
          y * s + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y};
}

namespace {

void requireFinite(double v, const char* name) {
  if (!std::isfinite(v))
    throw std::invalid_argument(std::string("camera: ") + name + " must be finite, got " + std::to_string(v));
}

/// The undistortion map of an output grid of w x h pixels whose pixel (u, v) is the undistorted
/// full-resolution point (scale u + offset, scale v + offset): scale 1, offset 0 for the camera's
/// own grid, scale 2, offset 1/2 for pyramid level 1.
std::shared_ptr<const UndistortMap> buildMap(const PinholeCamera& cam, int w, int h, double scale, double offset) {
  auto map = std::make_shared<UndistortMap>();
  map->width = w;
  map->height = h;
  const std::size_t n = static_cast<std::size_t>(w) * static_cast<std::size_t>(h);
  map->src_x.resize(n);
  map->src_y.resize(n);
  map->base.resize(n);
  map->ax.resize(n);
  map->ay.resize(n);
  for (int v = 0; v < h; ++v) {
    for (int u = 0; u < w; ++u) {
      const double uf = scale * u + offset, vf = scale * v + offset;
      const Eigen::Vector2d xy((uf - cam.cx()) / cam.fx(), (vf - cam.cy()) / cam.fy());
      const Eigen::Vector2d d = cam.distortion().distort(xy);
      const std::size_t i = static_cast<std::size_t>(v) * w + u;
      const float sx = static_cast<float>(cam.fx() * d.x() + cam.cx());
      const float sy = static_cast<float>(cam.fy() * d.y() + cam.cy());
      map->src_x[i] = sx;
      map->src_y[i] = sy;
      const bool inside = sx >= 0.f && sy >= 0.f && sx < static_cast<float>(cam.width() - 1) &&
                          sy < static_cast<float>(cam.height() - 1);
      const int x0 = inside ? static_cast<int>(sx) : 0, y0 = inside ? static_cast<int>(sy) : 0;
      map->base[i] = inside ? y0 * cam.width() + x0 : -1;
      map->ax[i] = inside ? sx - static_cast<float>(x0) : 0.f;
      map->ay[i] = inside ? sy - static_cast<float>(y0) : 0.f;
    }
  }
  return map;
}

}  // namespace

PinholeCamera::PinholeCamera(double fx, double fy, double cx, double cy, int width, int height,
                             const Distortion& distortion)
    : fx_(fx), fy_(fy), cx_(cx), cy_(cy), width_(width), height_(height), distortion_(distortion) {
  requireFinite(fx, "fx");
  requireFinite(fy, "fy");
  requireFinite(cx, "cx");
  requireFinite(cy, "cy");
  if (!(fx > 0)) throw std::invalid_argument("camera: fx must be > 0, got " + std::to_string(fx));
  if (!(fy > 0)) throw std::invalid_argument("camera: fy must be > 0, got " + std::to_string(fy));
  if (width <= 0) throw std::invalid_argument("camera: width must be > 0, got " + std::to_string(width));
  if (height <= 0) throw std::invalid_argument("camera: height must be > 0, got " + std::to_string(height));
  requireFinite(distortion.k1, "distortion k1");
  requireFinite(distortion.k2, "distortion k2");
  requireFinite(distortion.p1, "distortion p1");
  requireFinite(distortion.p2, "distortion p2");
  requireFinite(distortion.k3, "distortion k3");
  if (hasDistortion()) {
    map_ = buildMap(*this, width, height, 1.0, 0.0);
    if (width >= 2 && height >= 2) half_map_ = buildMap(*this, width / 2, height / 2, 2.0, 0.5);
  }
}

Eigen::Matrix3d PinholeCamera::K() const {
  Eigen::Matrix3d k;
  k << fx_, 0, cx_, 0, fy_, cy_, 0, 0, 1;
  return k;
}

PinholeCamera PinholeCamera::undistorted() const {
  return PinholeCamera(fx_, fy_, cx_, cy_, width_, height_);
}

PinholeCamera PinholeCamera::atLevel(int level) const {
  if (level < 0) throw std::invalid_argument("camera: level must be >= 0, got " + std::to_string(level));
  const double s = std::ldexp(1.0, -level);
  const int w = width_ >> level, h = height_ >> level;
  if (w <= 0 || h <= 0)
    throw std::invalid_argument("camera: level " + std::to_string(level) + " is smaller than one pixel");
  return PinholeCamera(fx_ * s, fy_ * s, (cx_ + 0.5) * s - 0.5, (cy_ + 0.5) * s - 0.5, w, h);
}

}  // namespace densevo
