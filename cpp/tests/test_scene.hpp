/// @file test_scene.hpp
/// A small ray-cast scene for C++ tests: the inside of a box (five planes) with a smooth,
/// band-limited procedural texture defined in world coordinates. Frames are rendered by
/// intersecting each pixel's ray with the planes, not by warping an image, so alignment
/// tests do not use the model under test to make their data. Also the helpers that several
/// tests share: a rendered frame pair, the LevelContext of a level, bitwise comparisons.
#pragma once

#include "densevo/camera/pinhole.hpp"
#include "densevo/image/image.hpp"
#include "densevo/lie/se3.hpp"
#include "densevo/odometry/frame.hpp"
#include "densevo/optim/residuals.hpp"

#include <Eigen/Core>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <memory>
#include <random>
#include <vector>

namespace densevo {
namespace test {

struct BoxScene {
  // Planes n . X = d in world coordinates (inside of a box around the origin).
  std::vector<Eigen::Vector4d> planes{
      {0, 0, 1, 3.0},    // back wall z = 3
      {1, 0, 0, 2.0},    // right wall x = 2
      {1, 0, 0, -2.0},   // left wall x = -2
      {0, 1, 0, 1.2},    // floor y = 1.2 (y down)
      {0, 1, 0, -1.5},   // ceiling
  };
  double texture_scale = 1.0;

  /// Smooth texture in [0.1, 0.9]: sums of sinusoids of world position (wavelengths 8-60 cm).
  double texture(const Eigen::Vector3d& X) const {
    const double s = texture_scale;
    double v = 0.5;
    v += 0.12 * std::sin(s * (11.0 * X.x() + 7.0 * X.y() + 3.0 * X.z()));
    v += 0.10 * std::sin(s * (-6.0 * X.x() + 13.0 * X.y() + 9.0 * X.z()) + 0.7);
    v += 0.08 * std::sin(s * (23.0 * X.x() - 17.0 * X.y() + 19.0 * X.z()) + 1.3);
    v += 0.06 * std::sin(s * (31.0 * X.y() + 29.0 * X.z() - 37.0 * X.x()) + 2.1);
    return v;
  }

  /// Nearest hit along the ray o + s d (s > 0); returns false when nothing is hit.
  bool intersect(const Eigen::Vector3d& o, const Eigen::Vector3d& d, Eigen::Vector3d* hit) const {
    double best = std::numeric_limits<double>::infinity();
    for (const auto& p : planes) {
      const double den = p.head<3>().dot(d);
      if (std::abs(den) < 1e-12) continue;
      const double s = (p(3) - p.head<3>().dot(o)) / den;
      if (s > 1e-9 && s < best) best = s;
    }
    if (!std::isfinite(best)) return false;
    *hit = o + best * d;
    return true;
  }

  /// Renders intensity (mean of ss x ss sub-pixel samples) and z-depth (pixel-centre ray) of
  /// a camera at pose T_world_cam.
  void render(const PinholeCamera& cam, const SE3d& T_world_cam, Image<float>& I, Image<float>& Z, int ss = 3) const {
    I.resize(cam.width(), cam.height());
    Z.resize(cam.width(), cam.height());
    const Eigen::Matrix3d R = T_world_cam.rotationMatrix();
    const Eigen::Vector3d o = T_world_cam.translation();
    for (int v = 0; v < cam.height(); ++v) {
      for (int u = 0; u < cam.width(); ++u) {
        double acc = 0;
        for (int sy = 0; sy < ss; ++sy)
          for (int sx = 0; sx < ss; ++sx) {
            const double uu = u + (sx + 0.5) / ss - 0.5, vv = v + (sy + 0.5) / ss - 0.5;
            const Eigen::Vector3d d = R * Eigen::Vector3d((uu - cam.cx()) / cam.fx(), (vv - cam.cy()) / cam.fy(), 1.0);
            Eigen::Vector3d X;
            acc += intersect(o, d, &X) ? texture(X) : 0.0;
          }
        I(u, v) = static_cast<float>(acc / (ss * ss));
        const Eigen::Vector3d dc((u - cam.cx()) / cam.fx(), (v - cam.cy()) / cam.fy(), 1.0);
        Eigen::Vector3d X;
        Z(u, v) = intersect(o, R * dc, &X) ? static_cast<float>((T_world_cam.inverse() * X).z())
                                           : std::numeric_limits<float>::quiet_NaN();
      }
    }
  }
};

inline PinholeCamera testCamera(int w = 160, int h = 120) {
  const double s = w / 640.0;
  return PinholeCamera(525.0 * s, 525.0 * s, (319.5 + 0.5) * s - 0.5, (239.5 + 0.5) * s - 0.5, w, h);
}

/// An 8-bit image of width x height with `channels` (1 gray, 3 RGB) interleaved channels and
/// packed rows, as the core's colour input.
inline ColorInput packedColor(const std::uint8_t* data, int width, int height, int channels) {
  ColorInput ci;
  ci.data = data;
  ci.width = width;
  ci.height = height;
  ci.channels = channels;
  ci.row_stride = channels * width;
  ci.pixel_stride = channels;
  return ci;
}

/// A uint16 depth image of width x height (depth * 5000) with packed rows, as the core's depth
/// input.
inline DepthInput packedDepth(const std::uint16_t* data, int width, int height) {
  DepthInput di;
  di.data = data;
  di.width = width;
  di.height = height;
  di.row_stride = 2 * width;
  di.pixel_stride = 2;
  return di;
}

/// A frame from float intensity and depth images.
inline std::unique_ptr<RgbdFrame> makeFrame(const PinholeCamera& cam, const Image<float>& I, const Image<float>& Z) {
  ColorInput ci;
  ci.type = ColorInput::Type::Float32;
  ci.data = reinterpret_cast<const std::uint8_t*>(I.data());
  ci.width = I.width();
  ci.height = I.height();
  ci.channels = 1;
  ci.row_stride = static_cast<std::ptrdiff_t>(I.width() * sizeof(float));
  ci.pixel_stride = sizeof(float);
  DepthInput di;
  di.type = DepthInput::Type::Float32;
  di.data = Z.data();
  di.width = Z.width();
  di.height = Z.height();
  di.row_stride = static_cast<std::ptrdiff_t>(Z.width() * sizeof(float));
  di.pixel_stride = sizeof(float);
  return std::make_unique<RgbdFrame>(cam, ci, di);
}

/// Renders a frame of the scene at T_world_cam.
inline std::unique_ptr<RgbdFrame> renderFrame(const BoxScene& scene, const PinholeCamera& cam, const SE3d& T_world_cam,
                                              int ss = 3) {
  Image<float> I, Z;
  scene.render(cam, T_world_cam, I, Z, ss);
  return makeFrame(cam, I, Z);
}

/// Two frames of the box scene at 320x240 that share one depth image, as TUM lists associated by
/// nearest timestamp can pair them: `ref` at the origin, `cur` the colour seen by the camera
/// moved by the inverse of T_cur_ref with `ref`'s depth. The depth residuals are all zero at the
/// identity; a depth term that trusted them would pin the estimate there.
struct FramesSharingDepth {
  std::unique_ptr<RgbdFrame> ref, cur;
  explicit FramesSharingDepth(const SE3d& T_cur_ref) {
    const PinholeCamera cam = testCamera(320, 240);
    BoxScene scene;
    Image<float> I0, Z0, I1, Z1;
    scene.render(cam, SE3d(), I0, Z0, 3);
    scene.render(cam, T_cur_ref.inverse(), I1, Z1, 3);
    ref = makeFrame(cam, I0, Z0);
    cur = makeFrame(cam, I1, Z0);  // the current colour with the reference's depth
  }
};

/// The adaptive selection rule with the small blocks the tests use (16 px, block factor 0.5,
/// floor 0.25) and at most `density` of each block's pixels.
inline SelectionParams adaptiveSelection(float density = 1.f) {
  SelectionParams p;
  p.rule = SelectionRule::Adaptive;
  p.block = 16;
  p.block_factor = 0.5f;
  p.floor = 0.25f;
  p.density = density;
  return p;
}

/// The LevelContext of pyramid level `level` for a residual term aligning `cur` to `ref`: the
/// reference points chosen by `selection`, the current frame's intensity and depth gradients and
/// the intrinsics of `level_cam`, the camera of that level.
inline LevelContext levelContext(const RgbdFrame& ref, const RgbdFrame& cur, int level,
                                 const SelectionParams& selection, const PinholeCamera& level_cam) {
  LevelContext c;
  c.ref = &ref.referencePoints(level, selection);
  c.cur_intensity = &cur.intensityGradient(level);
  c.cur_depth = &cur.depthGradient(level);
  c.fx = static_cast<float>(level_cam.fx());
  c.fy = static_cast<float>(level_cam.fy());
  c.cx = static_cast<float>(level_cam.cx());
  c.cy = static_cast<float>(level_cam.cy());
  return c;
}

/// Two frames of the box scene at 320x240: `ref` at the origin and `cur` moved by the inverse of
/// a known T_cur_ref (a few cm and about a degree about each axis), the residual tests' data.
struct FramePair {
  PinholeCamera cam = testCamera(320, 240);
  BoxScene scene;
  std::unique_ptr<RgbdFrame> ref, cur;
  SE3d T_cur_ref;
  explicit FramePair(double texture_scale = 1.0) {
    scene.texture_scale = texture_scale;
    Eigen::Matrix<double, 6, 1> xi;
    xi << 0.03, -0.02, 0.04, 0.01, -0.02, 0.015;
    T_cur_ref = SE3d::exp(xi);
    ref = renderFrame(scene, cam, SE3d());
    cur = renderFrame(scene, cam, T_cur_ref.inverse());
  }
};

/// The LevelContext of `level` of a FramePair (gradient threshold 0.01; `depth`: also the points
/// the depth term uses).
inline LevelContext levelContext(const FramePair& p, int level, bool depth) {
  return levelContext(*p.ref, *p.cur, level, {0.01f, depth}, p.cam.atLevel(level));
}

/// Same size and the same bytes.
template <class T>
bool bitIdentical(const Image<T>& a, const Image<T>& b) {
  return a.width() == b.width() && a.height() == b.height() &&
         std::memcmp(a.data(), b.data(), a.size() * sizeof(T)) == 0;
}

/// Same length and the same bytes (std::vector and the like).
template <class V>
bool bitIdenticalVec(const V& a, const V& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(a[0])) == 0;
}

}  // namespace test
}  // namespace densevo
