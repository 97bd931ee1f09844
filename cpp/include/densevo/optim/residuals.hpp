/// @file residuals.hpp
/// Residual terms of direct RGB-D alignment as interchangeable strategies, and the buffers
/// their residuals and Jacobians are written to.
///
/// Both terms are functions of the right increment delta of T = T_cur_ref * exp(delta), with
/// delta = [v; w]. For a reference point P (reference camera) the warped point is
/// p = R P + t (current camera), and with the right increment
///   dp/d(delta) = R [ I | -hat(P) ],
/// so for any residual whose derivative w.r.t. p is the row a^T (3 values), with b = R^T a,
///   dr/d(delta) = [ b^T, (P x b)^T ].
#pragma once

#include "densevo/image/image.hpp"
#include "densevo/odometry/frame.hpp"

#include <Eigen/Core>

#include <cstddef>
#include <vector>

namespace densevo {

/// Structure-of-arrays store of residuals: value, Jacobian row (6 floats) and the index of the
/// reference point. Sized once (capacity = number of reference points), then reused. With the
/// affine brightness model (LevelContext::brightness) the photometric term also writes the
/// reference intensity I1 of every residual to `i1`: the Jacobian of r w.r.t. the gain is I1,
/// w.r.t. the offset 1.
struct ResidualBuffer {
  std::vector<float> r;
  std::vector<float> j[6];
  std::vector<float> i1;
  std::vector<std::int32_t> point;
  std::size_t count = 0;

  void reserve(std::size_t n, bool intensity = false) {
    if (intensity && i1.size() < n) i1.resize(n);
    if (r.size() >= n) return;
    r.resize(n);
    for (auto& c : j) c.resize(n);
    point.resize(n);
  }
};

/// Everything one residual evaluation needs about one pyramid level.
struct LevelContext {
  const ReferencePoints* ref = nullptr;
  const Image<Texel4>* cur_intensity = nullptr;  ///< (I2, dI2/du, dI2/dv, 0)
  const Image<Texel4>* cur_depth = nullptr;      ///< (Z2, dZ2/du, dZ2/dv, 0), NaN = missing
  float fx = 0, fy = 0, cx = 0, cy = 0;           ///< intrinsics of this level
  float min_depth = 0.1f;                         ///< warped points nearer than this are dropped
  /// Affine brightness of the photometric residual, r = (gain I1 + offset) - I2(pi(p)): the
  /// current image seen as an affine function of the reference one (Engel, Koltun, Cremers,
  /// "Direct Sparse Odometry", TPAMI 2018, Sec. 2.1, in its linear form). (1, 0) = none.
  float gain = 1.f, offset = 0.f;
  /// The brightness is estimated: the photometric term writes I1 to ResidualBuffer::i1.
  bool brightness = false;
};

/// A residual term: evaluates reference points [begin, end) at T_cur_ref = (R, t) and writes
/// the valid ones compactly to out starting at out_begin; returns how many it wrote.
class ResidualTerm {
 public:
  virtual ~ResidualTerm() = default;
  virtual const char* name() const = 0;
  virtual std::size_t evaluate(const LevelContext& ctx, const Eigen::Matrix3f& R, const Eigen::Vector3f& t,
                               std::size_t begin, std::size_t end, ResidualBuffer& out,
                               std::size_t out_begin) const = 0;
  /// Residual rows per point: 1, or 2 for a term with a vector residual per point (the joint
  /// photometric + depth term, residuals_joint.hpp).
  virtual int rows() const { return 1; }
  /// Whether row 0 is the photometric residual (I1 - I2), on which the affine brightness model
  /// of LevelContext acts and whose reference intensities go to ResidualBuffer::i1.
  virtual bool photometricRow() const { return false; }
  /// Evaluation of all rows: row k of the valid points to out[k] (rows() buffers), at the same
  /// positions in every buffer. The default is evaluate() into out[0].
  virtual std::size_t evaluateRows(const LevelContext& ctx, const Eigen::Matrix3f& R, const Eigen::Vector3f& t,
                                   std::size_t begin, std::size_t end, ResidualBuffer* const* out,
                                   std::size_t out_begin) const {
    return evaluate(ctx, R, t, begin, end, *out[0], out_begin);
  }
};

/// The lecture's photometric residual r(x, xi) = I1(x) - I2(pi(T(xi) Z(x) K^-1 x)) (with the
/// affine brightness of LevelContext, gain I1(x) + offset in place of I1(x)),
/// with dr/dp = -grad I2(pi(p)) * d pi/d p (bilinearly interpolated central-difference
/// gradients of the current image).
class PhotometricResidual final : public ResidualTerm {
 public:
  const char* name() const override { return "photometric"; }
  bool photometricRow() const override { return true; }
  std::size_t evaluate(const LevelContext& ctx, const Eigen::Matrix3f& R, const Eigen::Vector3f& t,
                       std::size_t begin, std::size_t end, ResidualBuffer& out,
                       std::size_t out_begin) const override;
};

/// The geometric residual of Kerl, Sturm, Cremers, "Dense Visual SLAM for RGB-D Cameras",
/// IROS 2013: r_Z = Z2(pi(p)) - [p]_z, the current depth at the warped pixel minus the depth of
/// the warped point; dr/dp = grad Z2 * d pi/d p - e_z^T. Invalid where Z2 or its gradient is
/// missing at any of the four pixels of the lookup.
class DepthResidual final : public ResidualTerm {
 public:
  const char* name() const override { return "depth"; }
  std::size_t evaluate(const LevelContext& ctx, const Eigen::Matrix3f& R, const Eigen::Vector3f& t,
                       std::size_t begin, std::size_t end, ResidualBuffer& out,
                       std::size_t out_begin) const override;
};

}  // namespace densevo
