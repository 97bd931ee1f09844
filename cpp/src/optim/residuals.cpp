#include "densevo/optim/residuals.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>

#include "densevo/simd/dispatch.hpp"
#include "densevo/simd/simd.hpp"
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

std::size_t evaluateWith(const simd::Kernel<kernels::EvaluateResidualsFn>& kernel, const Image<Texel4>& image,
                         const LevelContext& c, const Eigen::Matrix3f& R, const Eigen::Vector3f& t, std::size_t begin,
                         std::size_t end, ResidualBuffer& out, std::size_t out_begin) {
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
  float* const j[6] = {out.j[0].data() + out_begin, out.j[1].data() + out_begin, out.j[2].data() + out_begin,
                       out.j[3].data() + out_begin, out.j[4].data() + out_begin, out.j[5].data() + out_begin};
  float* const i1 = c.brightness && !out.i1.empty() ? out.i1.data() + out_begin : nullptr;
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

}  // namespace densevo
