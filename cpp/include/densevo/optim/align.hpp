/// @file align.hpp
/// Robust coarse-to-fine direct alignment of two RGB-D frames (Kerl, Sturm, Cremers, "Robust
/// Odometry Estimation for RGB-D Cameras", ICRA 2013), with an optional geometric term (Kerl et
/// al., IROS 2013), a Gaussian motion prior (MAP) and the pose covariance.
#pragma once

#include "densevo/lie/se3.hpp"
#include "densevo/odometry/frame.hpp"
#include "densevo/optim/align_options.hpp"
#include "densevo/optim/normal_equations.hpp"
#include "densevo/optim/residuals.hpp"
#include "densevo/robust/robust.hpp"

#include <Eigen/Core>

#include <string>
#include <vector>

namespace densevo {

/// One alignment problem: reference and current frame and the options. Holds the work
/// buffers, sized once (AlignmentProblem, problem.hpp); `linearize` and `run` can be used
/// separately (tests use both).
class Aligner {
 public:
  Aligner(const RgbdFrame& reference, const RgbdFrame& current, const AlignOptions& options);
  ~Aligner();
  Aligner(const Aligner&) = delete;
  Aligner& operator=(const Aligner&) = delete;

  /// Evaluates all residuals of `level` at T_cur_ref, estimates their scales and returns the
  /// normal equations of the data terms (no prior). sigma_* are in/out warm starts (<= 0 = none).
  NormalEquations linearize(int level, const SE3d& T_cur_ref, float* sigma = nullptr,
                            float* depth_sigma = nullptr);
  /// The whole coarse-to-fine estimation from `initial`; the prior mean is `prior_mean` when
  /// given, otherwise `initial`.
  AlignResult run(const SE3d& initial, const SE3d* prior_mean = nullptr);

 private:
  struct Impl;
  Impl* impl_;
};

/// Convenience: Aligner(reference, current, options).run(initial, prior_mean).
AlignResult align(const RgbdFrame& reference, const RgbdFrame& current, const AlignOptions& options,
                  const SE3d& initial = SE3d(), const SE3d* prior_mean = nullptr);

}  // namespace densevo
