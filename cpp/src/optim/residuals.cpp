#include "densevo/optim/residuals.hpp"

#include "densevo/optim/residuals_joint.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>

#include "densevo/simd/dispatch.hpp"
#include "densevo/simd/simd.hpp"
#include <math.h>
#include "residuals_kernels.hpp"

#define DENSEVO_ROWS_NAMESPACE generic
#include "residuals_rows.inc"
#undef DENSEVO_ROWS_NAMESPACE

namespace densevo {

namespace {

/// The two kernels of each term (residuals_rows.inc; the generic set is that source compiled
/// for the build's baseline).
const simd::Kernel<kernels::EvaluateResidualsFn> kEvaluatePhotometric{
    &kernels::generic::evaluatePhotometric, DENSEVO_AVX2_KERNEL(kernels::avx2::evaluatePhotometric)};
const simd::Kernel<kernels::EvaluateResidualsFn> kEvaluateDepth{
    &kernels::generic::evaluateDepth, DENSEVO_AVX2_KERNEL(kernels::avx2::evaluateDepth)};

const simd::Kernel<kernels::EvaluateJointFn> kEvaluateJoint{&kernels::generic::evaluateJoint,
                                                             DENSEVO_AVX2_KERNEL(kernels::avx2::evaluateJoint)};

/// The kernels' view of the reference points, the current image, the motion and the level.
kernels::ResidualInput residualInput(const Image<Texel4>& image, const LevelContext& c, const Eigen::Matrix3f& R,
                                     const Eigen::Vector3f& t) {
  const ReferencePoints& ref = *c.ref;
  const ImageView<const Texel4> img = image.view();
  kernels::ResidualInput in;
  in.x = ref.x.data();
  in.y = ref.y.data();
  in.z = ref.z.data();
  in.intensity = ref.intensity.data();
  in.texels = img.data ? img.data->c : nullptr;
  in.stride = img.stride;
  in.width = img.width;
  in.height = img.height;
  for (int a = 0; a < 3; ++a) {
    for (int b = 0; b < 3; ++b) in.R[3 * a + b] = R(a, b);
    in.t[a] = t(a);
  }
  in.fx = c.fx;
  in.fy = c.fy;
  in.cx = c.cx;
  in.cy = c.cy;
  in.zmin = c.min_depth;
  in.gain = c.gain;
  in.offset = c.offset;
  return in;
}

/// Where the reference intensities of the photometric row go (the brightness model's), or null.
float* brightnessRow(const LevelContext& c, ResidualBuffer& out, std::size_t out_begin) {
  return c.brightness && !out.i1.empty() ? out.i1.data() + out_begin : nullptr;
}

std::size_t evaluateWith(const simd::Kernel<kernels::EvaluateResidualsFn>& kernel, const Image<Texel4>& image,
                         const LevelContext& c, const Eigen::Matrix3f& R, const Eigen::Vector3f& t, std::size_t begin,
                         std::size_t end, ResidualBuffer& out, std::size_t out_begin) {
  const kernels::ResidualInput in = residualInput(image, c, R, t);
  float* const j[6] = {out.j[0].data() + out_begin, out.j[1].data() + out_begin, out.j[2].data() + out_begin,
                       out.j[3].data() + out_begin, out.j[4].data() + out_begin, out.j[5].data() + out_begin};
  float* const i1 = brightnessRow(c, out, out_begin);
  return kernel.get()(in, begin, end, out.r.data() + out_begin, j, out.point.data() + out_begin, i1);
}

}  // namespace

std::size_t PhotometricResidual::evaluate(const LevelContext& c, const Eigen::Matrix3f& R, const Eigen::Vector3f& t,
                                          std::size_t begin, std::size_t end, ResidualBuffer& out,
                                          std::size_t out_begin) const {
  return evaluateWith(kEvaluatePhotometric, *c.cur_intensity, c, R, t, begin, end, out, out_begin);
}

std::size_t DepthResidual::evaluate(const LevelContext& c, const Eigen::Matrix3f& R, const Eigen::Vector3f& t,
                                    std::size_t begin, std::size_t end, ResidualBuffer& out,
                                    std::size_t out_begin) const {
  return evaluateWith(kEvaluateDepth, *c.cur_depth, c, R, t, begin, end, out, out_begin);
}

std::size_t PhotometricDepthResidual::evaluate(const LevelContext& c, const Eigen::Matrix3f& R,
                                               const Eigen::Vector3f& t, std::size_t begin, std::size_t end,
                                               ResidualBuffer& out, std::size_t out_begin) const {
  ResidualBuffer* bufs[2] = {&out, nullptr};
  return evaluateRows(c, R, t, begin, end, bufs, out_begin);
}

std::size_t PhotometricDepthResidual::evaluateRows(const LevelContext& c, const Eigen::Matrix3f& R,
                                                   const Eigen::Vector3f& t, std::size_t begin, std::size_t end,
                                                   ResidualBuffer* const* out, std::size_t out_begin) const {
  // One pass over the points: the warp, the projection and the bookkeeping are shared by both
  // rows, which is what two separate terms would each pay. The brightness model acts on the
  // photometric row (gain and offset of the context, 1 and 0 without the model).
  kernels::ResidualInput in = residualInput(*c.cur_intensity, c, R, t);
  const ImageView<const Texel4> dep = c.cur_depth->view();
  in.depth_texels = dep.data ? dep.data->c : nullptr;
  in.depth_stride = dep.stride;
  in.depth_every = stride_;
  in.max_depth_slope = max_slope_;
  ResidualBuffer& o0 = *out[0];
  ResidualBuffer* o1 = out[1];
  auto cols = [&](ResidualBuffer& b, float** j) {
    for (int a = 0; a < 6; ++a) j[a] = b.j[a].data() + out_begin;
  };
  float* j0[6];
  float* j1[6] = {};
  cols(o0, j0);
  if (o1) cols(*o1, j1);
  float* const i1 = brightnessRow(c, o0, out_begin);
  const std::size_t n = kEvaluateJoint.get()(in, begin, end, o0.r.data() + out_begin, j0,
                                             o1 ? o1->r.data() + out_begin : nullptr, j1,
                                             o0.point.data() + out_begin, i1);
  if (o1) std::copy_n(o0.point.data() + out_begin, n, o1->point.data() + out_begin);
  return n;
}

}  // namespace densevo
