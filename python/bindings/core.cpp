// Python bindings of the densevo core (module densevo._core). The public Python API is
// re-exported by the pure-Python package densevo; see python/densevo/__init__.py.
#include "densevo/camera/pinhole.hpp"
#include "densevo/lie/se3.hpp"
#include "densevo/odometry/depth_check.hpp"
#include "densevo/odometry/frame.hpp"
#include "densevo/optim/align.hpp"
#include "densevo/parallel/buffer_cache.hpp"
#include "densevo/parallel/thread_pool.hpp"
#include "densevo/robust/robust.hpp"
#include "densevo/simd/dispatch.hpp"

#include <Eigen/Dense>
#include <nanobind/eigen/dense.h>
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/optional.h>
#include <nanobind/stl/pair.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include <cmath>
#include <sstream>
#include <stdexcept>
#include <string>

namespace nb = nanobind;
using namespace nb::literals;
using namespace densevo;

using Matrix4d = Eigen::Matrix4d;
using Matrix6d = Eigen::Matrix<double, 6, 6>;
using Vector6d = Eigen::Matrix<double, 6, 1>;
using AnyArray = nb::ndarray<nb::ro, nb::device::cpu>;

namespace {

[[noreturn]] void valueError(const std::string& msg) { throw nb::value_error(msg.c_str()); }

AnyArray asArray(nb::handle h, const char* name) {
  AnyArray a;
  if (!nb::try_cast<AnyArray>(h, a, false))
    valueError(std::string(name) + ": expected a numpy array, got " + nb::type_name(h.type()).c_str());
  return a;
}

std::string shapeString(const AnyArray& a) {
  std::string s = "(";
  for (size_t i = 0; i < a.ndim(); ++i) s += (i ? ", " : "") + std::to_string(a.shape(i));
  return s + (a.ndim() == 1 ? ",)" : ")");
}

std::string dtypeString(const AnyArray& a) {
  const auto d = a.dtype();
  const char* kind = d.code == (uint8_t)nb::dlpack::dtype_code::Float  ? "float"
                     : d.code == (uint8_t)nb::dlpack::dtype_code::UInt ? "uint"
                     : d.code == (uint8_t)nb::dlpack::dtype_code::Int  ? "int"
                     : d.code == (uint8_t)nb::dlpack::dtype_code::Bool ? "bool"
                                                                        : "other";
  return std::string(kind) + std::to_string(d.bits);
}

/// A float64 matrix argument of a fixed shape, with an error naming the argument.
template <int R, int C>
Eigen::Matrix<double, R, C> fixedMatrix(nb::handle h, const char* name) {
  nb::object np = nb::module_::import_("numpy");
  nb::object arr;
  try {
    arr = np.attr("asarray")(h, "dtype"_a = "float64");
  } catch (const nb::python_error&) {
    valueError(std::string(name) + ": expected a numeric array");
  }
  AnyArray a = nb::cast<AnyArray>(arr);
  const bool vec = (C == 1);
  const bool shape_ok = vec ? (a.ndim() == 1 && a.shape(0) == R) || (a.ndim() == 2 && a.shape(0) == R && a.shape(1) == 1)
                            : (a.ndim() == 2 && a.shape(0) == R && a.shape(1) == C);
  if (!shape_ok)
    valueError(std::string(name) + ": expected shape " +
               (vec ? "(" + std::to_string(R) + ",)" : "(" + std::to_string(R) + ", " + std::to_string(C) + ")") +
               ", got " + shapeString(a));
  Eigen::Matrix<double, R, C> m;
  const double* d = static_cast<const double*>(a.data());
  for (int r = 0; r < R; ++r)
    for (int c = 0; c < C; ++c) {
      const int64_t off = vec ? r * a.stride(0) : r * a.stride(0) + c * a.stride(1);
      m(r, c) = d[off];
    }
  if (!m.allFinite()) valueError(std::string(name) + ": expected finite values");
  return m;
}

SE3d poseArgument(nb::handle h, const char* name) {
  const Matrix4d T = fixedMatrix<4, 4>(h, name);
  const Eigen::Matrix3d R = T.topLeftCorner<3, 3>();
  if ((T.row(3) - Eigen::RowVector4d(0, 0, 0, 1)).cwiseAbs().maxCoeff() > 1e-9)
    valueError(std::string(name) + ": expected a rigid transform with last row [0, 0, 0, 1]");
  if ((R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() > 1e-5 || R.determinant() < 0)
    valueError(std::string(name) + ": expected a rotation matrix in the upper-left 3x3 block (orthonormal, det +1)");
  return SE3d::fromMatrix(T);
}

ColorInput colorInput(const AnyArray& a) {
  ColorInput in;
  const auto d = a.dtype();
  const bool u8 = d.code == (uint8_t)nb::dlpack::dtype_code::UInt && d.bits == 8;
  const bool f32 = d.code == (uint8_t)nb::dlpack::dtype_code::Float && d.bits == 32;
  if (!u8 && !f32) valueError("image: expected dtype uint8 (gray or RGB) or float32 (gray in [0, 1]), got " + dtypeString(a));
  if (f32) {
    if (a.ndim() != 2) valueError("image: a float32 image must be gray, shape (H, W); got " + shapeString(a));
    in.type = ColorInput::Type::Float32;
    in.channels = 1;
    in.data = static_cast<const std::uint8_t*>(a.data());
    in.height = static_cast<int>(a.shape(0));
    in.width = static_cast<int>(a.shape(1));
    in.row_stride = a.stride(0) * 4;
    in.pixel_stride = a.stride(1) * 4;
    return in;
  }
  if (a.ndim() == 2) {
    in.channels = 1;
  } else if (a.ndim() == 3 && (a.shape(2) == 3)) {
    in.channels = 3;
  } else {
    valueError("image: expected shape (H, W) gray or (H, W, 3) RGB, got " + shapeString(a));
  }
  in.data = static_cast<const std::uint8_t*>(a.data());
  in.height = static_cast<int>(a.shape(0));
  in.width = static_cast<int>(a.shape(1));
  in.row_stride = a.stride(0);
  in.pixel_stride = a.stride(1);
  in.channel_stride = in.channels == 3 ? a.stride(2) : 1;
  return in;
}

DepthInput depthInput(const AnyArray& a, double scale) {
  DepthInput in;
  const auto d = a.dtype();
  if (d.code == (uint8_t)nb::dlpack::dtype_code::UInt && d.bits == 16) {
    in.type = DepthInput::Type::UInt16;
  } else if (d.code == (uint8_t)nb::dlpack::dtype_code::Float && d.bits == 32) {
    in.type = DepthInput::Type::Float32;
  } else {
    valueError("depth: expected dtype uint16 (scaled by depth_scale) or float32 (metres), got " + dtypeString(a) +
               (d.bits == 8 ? " (8-bit depth cannot hold metric depth)" : ""));
  }
  if (a.ndim() != 2) valueError("depth: expected shape (H, W), got " + shapeString(a));
  const int64_t item = d.bits / 8;
  in.data = a.data();
  in.height = static_cast<int>(a.shape(0));
  in.width = static_cast<int>(a.shape(1));
  in.row_stride = a.stride(0) * item;
  in.pixel_stride = a.stride(1) * item;
  if (!(scale > 0) || !std::isfinite(scale)) valueError("depth_scale: expected a finite value > 0, got " + std::to_string(scale));
  in.scale = scale;
  return in;
}

nb::ndarray<nb::numpy, float> imageToNumpy(const Image<float>& img) {
  auto* copy = new std::vector<float>(img.data(), img.data() + img.size());
  nb::capsule owner(copy, [](void* p) noexcept { delete static_cast<std::vector<float>*>(p); });
  return nb::ndarray<nb::numpy, float>(copy->data(), {(size_t)img.height(), (size_t)img.width()}, owner);
}

std::string fmt(double v) {
  std::ostringstream os;
  os << v;
  return os.str();
}

// ---------------------------------------------------------------- Robust weight options
// A weight function and its parameter (weight / weight_param, depth_weight / depth_weight_param)
// are one setting, and the outcome must not depend on the order in which they are given: the
// parameter is the function's conventional value (RobustWeight::defaultParam) until it is set,
// and setting the function keeps a parameter that was set. "Set" is read from the value: a
// parameter equal to the current function's default counts as not set. The keyword constructor
// applies the functions first, so there the order never matters, not even for a parameter that
// happens to equal a default.

/// Sets the parameter of `w` (option `param_name`) after checking that it applies to w's function.
void setWeightParam(RobustWeight& w, float p, const std::string& param_name, const std::string& weight_name) {
  if (w.type == WeightFunction::L2) {
    if (p != 0.f)
      valueError(param_name + ": " + weight_name +
                 " 'l2' has no parameter, got " + fmt(p) +
                 " (give it with huber, laplace, cauchy, tukey or student_t, or leave it out)");
    w.param = 0.f;
    return;
  }
  RobustWeight next{w.type, p};
  try {
    next.validate();
  } catch (const std::invalid_argument&) {
    valueError(param_name + ": expected a finite value > 0 for " + weight_name + " '" + toString(w.type) +
               "' (conventionally " + fmt(RobustWeight::defaultParam(w.type)) + "), got " + fmt(p));
  }
  w = next;
}

/// Sets the function of `w` (option `weight_name`) to `name`, keeping a parameter that was set.
void setWeightFunction(RobustWeight& w, const std::string& name, const std::string& weight_name,
                       const std::string& param_name) {
  const WeightFunction t = parseWeightFunction(name);
  const bool param_set = w.param != RobustWeight::defaultParam(w.type);
  if (!param_set) {
    w = RobustWeight::withDefaultParam(t);
    return;
  }
  if (t == WeightFunction::L2)
    valueError(weight_name + ": 'l2' has no parameter, but " + param_name + " is set to " + fmt(w.param) +
               " for '" + toString(w.type) + "'; set it back to that function's default (" +
               fmt(RobustWeight::defaultParam(w.type)) + ") first, or make new options with " + weight_name +
               "='l2'");
  w.type = t;  // the parameter that was set now belongs to the new function (any value > 0 fits)
}

std::string optionsRepr(const AlignOptions& o) {
  std::ostringstream os;
  os << "AlignOptions(levels=" << o.levels << ", finest_level=" << o.finest_level << ", threads=" << o.threads
     << ", solver='" << toString(o.solver) << "', max_iterations=" << o.max_iterations;
  if (!o.max_iterations_per_level.empty()) {
    os << ", max_iterations_per_level=[";
    for (size_t i = 0; i < o.max_iterations_per_level.size(); ++i) os << (i ? ", " : "") << o.max_iterations_per_level[i];
    os << "]";
  }
  os << ", step_tolerance=" << o.step_tolerance << ", step_pixel_tolerance=" << o.step_pixel_tolerance << ", cost_tolerance=" << o.cost_tolerance << ", weight='"
     << toString(o.weight.type) << "', weight_param=" << o.weight.param << ", scale_estimator='"
     << toString(o.scale.type) << "', selection='" << toString(o.selection) << "'";
  if (o.selection == SelectionRule::Threshold)
    os << ", min_gradient=" << o.min_gradient;
  else
    os << ", selection_block=" << o.selection_block << ", selection_block_factor=" << o.selection_block_factor
       << ", selection_floor=" << o.selection_floor << ", selection_density=" << o.selection_density;
  os << ", brightness='" << toString(o.brightness) << "', geometric_weight=" << o.geometric_weight;
  if (o.geometric_weight > 0)
    os << ", depth_weight='" << toString(o.depth_weight.type) << "', depth_weight_param=" << o.depth_weight.param;
  if (o.joint_depth) os << ", joint_depth=True, joint_nu=" << o.joint_nu;
  if (!o.prior_information.isZero(0.0)) os << ", prior_information=diag(" << o.prior_information.diagonal().transpose() << ")";
  os << ", covariance_window=" << o.covariance_window << ")";
  return os.str();
}

}  // namespace

NB_MODULE(_core, m) {
  m.doc() = "densevo core: SE(3), cameras, RGB-D frames and robust direct alignment";

  // ---------------------------------------------------------------- build and kernels
  m.def(
      "build_info",
      [] {
        nb::dict d;
        d["kernels"] = simd::kernelSetName(simd::activeKernels());
        d["cpu_features"] = simd::cpuFeatures().names();
        d["compiler"] = simd::buildCompiler();
        const std::string march = simd::buildMarch();
        d["march"] = march.empty() ? std::string("default") : march;
        d["simd_built"] = simd::avx2Built() ? "avx2+fma" : "";
        d["avx2_usable"] = simd::avx2Usable();
        return d;
      },
      "How the core was built and which kernels run: {'kernels': 'avx2+fma' or 'generic' (the set in use), "
      "'cpu_features': the relevant features of this CPU (space-separated), 'compiler', 'march' (the -march= of "
      "the build, 'default' for the compiler's baseline), 'simd_built': 'avx2+fma' when the AVX2 kernels are "
      "compiled in, else '', 'avx2_usable': whether this CPU and OS can run them}.");
  m.def(
      "set_kernels", [](const std::string& name) { simd::setKernels(name); }, "name"_a,
      "Chooses the kernels from now on: 'generic' (portable), 'avx2+fma' (ValueError where not available) or "
      "'auto' (the default choice: 'generic' if the environment variable DENSEVO_KERNELS is 'generic', else the "
      "best this CPU runs). Call it before starting work, not while other threads align.");

  // ---------------------------------------------------------------- Lie groups
  m.def("se3_exp", [](nb::handle xi) { return SE3d::exp(fixedMatrix<6, 1>(xi, "xi")).matrix(); }, "xi"_a,
        "Exponential map of SE(3): twist xi = [v; w] (translation first) -> 4x4 transform.");
  m.def("se3_log", [](nb::handle T) { return Vector6d(poseArgument(T, "T").log()); }, "T"_a,
        "Logarithm of SE(3): 4x4 rigid transform -> twist [v; w]; rotation angle in [0, pi].");
  m.def("se3_adjoint", [](nb::handle T) { return Matrix6d(poseArgument(T, "T").Adj()); }, "T"_a,
        "Adjoint of SE(3) in [v; w] order: [[R, hat(t) R], [0, R]], so T exp(x) T^-1 = exp(Adj(T) x).");
  m.def("se3_left_jacobian", [](nb::handle xi) { return Matrix6d(SE3d::leftJacobian(fixedMatrix<6, 1>(xi, "xi"))); },
        "xi"_a, "Left Jacobian of SE(3): exp(xi + d) ~ exp(J_l d) exp(xi).");
  m.def("se3_right_jacobian", [](nb::handle xi) { return Matrix6d(SE3d::rightJacobian(fixedMatrix<6, 1>(xi, "xi"))); },
        "xi"_a, "Right Jacobian of SE(3): exp(xi + d) ~ exp(xi) exp(J_r d).");
  m.def("so3_exp", [](nb::handle w) { return Eigen::Matrix3d(SO3d::exp(fixedMatrix<3, 1>(w, "omega")).matrix()); },
        "omega"_a, "Exponential map of SO(3): rotation vector -> 3x3 rotation matrix.");
  m.def("so3_log",
        [](nb::handle R) {
          const Eigen::Matrix3d M = fixedMatrix<3, 3>(R, "R");
          if ((M.transpose() * M - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() > 1e-5 || M.determinant() < 0)
            valueError("R: expected a rotation matrix (orthonormal, det +1)");
          return Eigen::Vector3d(SO3d::fromMatrix(M).log());
        },
        "R"_a, "Logarithm of SO(3): 3x3 rotation matrix -> rotation vector (angle in [0, pi]).");

  // ---------------------------------------------------------------- Parallel policy
  m.def("thread_pool_spin_us", &threadPoolSpinMicroseconds,
        "How long idle worker threads spin before they sleep, in microseconds. Precedence: the last "
        "set_thread_pool_spin_us call, else the environment variable DENSEVO_SPIN_US (read once, at the "
        "first use), else 30000 (a frame interval at 30 Hz).");
  m.def(
      "set_thread_pool_spin_us",
      [](long us) {
        if (us < 0 || us > kMaxSpinMicroseconds)
          valueError("spin_us: expected 0.." + std::to_string(kMaxSpinMicroseconds) + " microseconds, got " +
                     std::to_string(us));
        setThreadPoolSpinMicroseconds(us);
      },
      "spin_us"_a,
      "Sets how long idle worker threads spin before they sleep (0..10000000 us), for every pool, existing "
      "ones included. 0 lets a host on battery keep no core awake between frames, at the cost of a wake-up "
      "per pass; the default 30000 keeps the workers awake from one frame to the next at 30 Hz. Overrides "
      "DENSEVO_SPIN_US.");
  m.def(
      "buffer_cache_limits",
      []() {
        const BufferCacheLimits l = bufferCacheLimits();
        return std::make_pair(l.max_bytes, l.max_blocks);
      },
      "(max_bytes, max_blocks) of the process-wide cache of freed frame buffers (defaults 64 MiB, 128).");
  m.def(
      "set_buffer_cache_limits",
      [](std::size_t max_bytes, std::size_t max_blocks) { setBufferCacheLimits({max_bytes, max_blocks}); },
      "max_bytes"_a = kMaxCachedBytes, "max_blocks"_a = kMaxCachedBlocks,
      "Bounds the process-wide cache of freed frame buffers (about two frames of 640x480 with the defaults, "
      "64 MiB and 128 buffers); cached buffers beyond the new limits are freed at once. 0 caches nothing.");
  m.def("cached_buffer_bytes", []() { return cachedBufferBytes(); }, "Bytes of freed frame buffers held by the cache.");

  // ---------------------------------------------------------------- Camera
  nb::class_<PinholeCamera>(m, "PinholeCamera",
                            "Pinhole intrinsics with optional Brown-Conrady distortion (k1, k2, p1, p2, k3). "
                            "Integer pixel coordinates are pixel centres.")
      .def("__init__",
           [](PinholeCamera* self, double fx, double fy, double cx, double cy, int width, int height,
              nb::handle distortion) {
             Distortion d;
             if (!distortion.is_none()) {
               const Eigen::Matrix<double, 5, 1> k = fixedMatrix<5, 1>(distortion, "distortion");
               d = {k(0), k(1), k(2), k(3), k(4)};
             }
             new (self) PinholeCamera(fx, fy, cx, cy, width, height, d);
           },
           "fx"_a, "fy"_a, "cx"_a, "cy"_a, "width"_a, "height"_a, "distortion"_a = nb::none())
      .def_prop_ro("fx", &PinholeCamera::fx)
      .def_prop_ro("fy", &PinholeCamera::fy)
      .def_prop_ro("cx", &PinholeCamera::cx)
      .def_prop_ro("cy", &PinholeCamera::cy)
      .def_prop_ro("width", &PinholeCamera::width)
      .def_prop_ro("height", &PinholeCamera::height)
      .def_prop_ro("K", &PinholeCamera::K)
      .def_prop_ro("distortion",
                   [](const PinholeCamera& c) -> std::optional<std::vector<double>> {
                     if (!c.hasDistortion()) return std::nullopt;
                     const Distortion& d = c.distortion();
                     return std::vector<double>{d.k1, d.k2, d.p1, d.p2, d.k3};
                   })
      .def("at_level", &PinholeCamera::atLevel, "level"_a,
           "Intrinsics of pyramid level `level` of the undistorted images: f/2^l, (c+0.5)/2^l-0.5.")
      .def("undistorted", &PinholeCamera::undistorted)
      .def("project",
           [](const PinholeCamera& c, nb::handle p) -> std::optional<Eigen::Vector2d> {
             Eigen::Vector2d uv;
             if (!c.project<double>(fixedMatrix<3, 1>(p, "p"), &uv)) return std::nullopt;
             return uv;
           },
           "p"_a, "Pixel of a camera-frame point (None when z <= 0); distortion is not applied.")
      .def("__repr__", [](const PinholeCamera& c) {
        std::ostringstream os;
        os << "PinholeCamera(fx=" << c.fx() << ", fy=" << c.fy() << ", cx=" << c.cx() << ", cy=" << c.cy()
           << ", width=" << c.width() << ", height=" << c.height();
        if (c.hasDistortion()) {
          const Distortion& d = c.distortion();
          os << ", distortion=[" << d.k1 << ", " << d.k2 << ", " << d.p1 << ", " << d.p2 << ", " << d.k3 << "]";
        }
        os << ")";
        return os.str();
      });

  // ---------------------------------------------------------------- Frame
  nb::class_<RgbdFrame>(m, "RgbdFrame",
                        "An RGB-D frame, undistorted once; its pyramid, gradients and reference points are built "
                        "on first use and kept; `threads` prepare it (results do not depend on it). With `finest_level` "
                        ">= 1 (the alignment's), level 1 is made straight from the input images (resampled through "
                        "the undistortion with lens distortion, 2x2 means without) and level 0 is never built.")
      .def("__init__",
           [](RgbdFrame* self, nb::handle image, nb::handle depth, const PinholeCamera& camera, double depth_scale,
              float min_depth, float max_depth, bool smooth, int threads, int finest_level) {
             const AnyArray img = asArray(image, "image");
             const AnyArray dep = asArray(depth, "depth");
             const ColorInput ci = colorInput(img);
             const DepthInput di = depthInput(dep, depth_scale);
             FrameOptions fo;
             fo.min_depth = min_depth;
             fo.max_depth = max_depth;
             fo.smooth = smooth;
             fo.threads = threads;
             fo.finest_level = finest_level;
             fo.validate();  // ValueError naming the option before any array is read
             if (ci.width != di.width || ci.height != di.height)
               valueError("depth: shape (" + std::to_string(di.height) + ", " + std::to_string(di.width) +
                          ") does not match image shape (" + std::to_string(ci.height) + ", " + std::to_string(ci.width) + ")");
             if (ci.width != camera.width() || ci.height != camera.height())
               valueError("image: size " + std::to_string(ci.width) + "x" + std::to_string(ci.height) +
                          " does not match the camera's " + std::to_string(camera.width()) + "x" +
                          std::to_string(camera.height()));
             nb::gil_scoped_release release;
             new (self) RgbdFrame(camera, ci, di, fo);
           },
           "image"_a, "depth"_a, "camera"_a, "depth_scale"_a = 5000.0, "min_depth"_a = 0.1f, "max_depth"_a = 10.0f,
           "smooth"_a = false, "threads"_a = 1, "finest_level"_a = 0)
      .def_prop_ro("width", &RgbdFrame::width)
      .def_prop_ro("height", &RgbdFrame::height)
      .def_prop_ro("camera", &RgbdFrame::camera)
      .def_prop_ro("valid_depth_ratio", &RgbdFrame::validDepthRatio)
      .def_prop_ro("max_levels", &RgbdFrame::maxLevels)
      .def("intensity", [](const RgbdFrame& f, int level) { return imageToNumpy(f.intensity(level)); }, "level"_a = 0,
           "Undistorted intensity in [0, 1] of a pyramid level (a copy).")
      .def("depth", [](const RgbdFrame& f, int level) { return imageToNumpy(f.depth(level)); }, "level"_a = 0,
           "Undistorted depth in metres of a pyramid level, NaN where missing (a copy).");

  // ---------------------------------------------------------------- Options
  nb::class_<AlignOptions> opts(m, "AlignOptions", "Every option of densevo.align; validated on construction.");
  opts.def("__init__",
           [](AlignOptions* self, nb::kwargs kwargs) {
             // Options are set through the Python properties of a fully built temporary, so
             // keyword arguments get exactly the conversions and checks of attribute access.
             AlignOptions tmp;
             nb::object obj = nb::cast(&tmp, nb::rv_policy::reference);
             // Two passes: the weight functions first, then everything else, so that a parameter
             // given with a function is that function's, whatever the order of the keywords.
             for (const bool weights : {true, false}) {
               for (auto [k, v] : kwargs) {
                 const std::string key = nb::cast<std::string>(k);
                 if ((key == "weight" || key == "depth_weight") != weights) continue;
                 if (key.rfind("_", 0) == 0 || !nb::hasattr(obj, key.c_str()) || key == "validate")
                   valueError("AlignOptions: unknown option '" + key + "'");
                 try {
                   nb::setattr(obj, key.c_str(), v);
                 } catch (const nb::python_error& e) {
                   // A value of the wrong type: one ValueError naming the option.
                   if (!e.matches(PyExc_TypeError)) throw;
                   valueError("AlignOptions: option '" + key + "' got " + nb::cast<std::string>(nb::repr(v)) +
                              " of type " + nb::type_name(v.type()).c_str());
                 }
               }
             }
             tmp.validate();
             new (self) AlignOptions(tmp);
           })
      .def_rw("levels", &AlignOptions::levels)
      .def_rw("finest_level", &AlignOptions::finest_level)
      .def_rw("threads", &AlignOptions::threads)
      .def_prop_rw("solver", [](const AlignOptions& o) { return std::string(toString(o.solver)); },
                   [](AlignOptions& o, const std::string& s) { o.solver = parseSolver(s); })
      .def_rw("max_iterations", &AlignOptions::max_iterations)
      .def_rw("max_iterations_per_level", &AlignOptions::max_iterations_per_level)
      .def_rw("step_tolerance", &AlignOptions::step_tolerance)
      .def_rw("step_pixel_tolerance", &AlignOptions::step_pixel_tolerance)
      .def_rw("cost_tolerance", &AlignOptions::cost_tolerance)
      .def_rw("lm_initial_lambda", &AlignOptions::lm_initial_lambda)
      .def_rw("lm_lambda_up", &AlignOptions::lm_lambda_up)
      .def_rw("lm_lambda_down", &AlignOptions::lm_lambda_down)
      .def_rw("lm_max_lambda", &AlignOptions::lm_max_lambda)
      .def_prop_rw("weight", [](const AlignOptions& o) { return std::string(toString(o.weight.type)); },
                   [](AlignOptions& o, const std::string& s) { setWeightFunction(o.weight, s, "weight", "weight_param"); },
                   "Weight function of the photometric term: l2, huber, laplace, cauchy, tukey, student_t. "
                   "weight_param is the function's default until it is set; setting the function keeps a "
                   "weight_param that was set, in whichever order the two are given.")
      .def_prop_rw("weight_param", [](const AlignOptions& o) { return o.weight.param; },
                   [](AlignOptions& o, float p) { setWeightParam(o.weight, p, "weight_param", "weight"); },
                   "Parameter of weight: Huber k, Cauchy c, Tukey c, Student-t nu, Laplace eps (finite, > 0); "
                   "l2 has none (0). Defaults: 1.345, 2.3849, 4.6851, 5, 0.01.")
      .def_prop_rw("scale_estimator", [](const AlignOptions& o) { return std::string(toString(o.scale.type)); },
                   [](AlignOptions& o, const std::string& s) { o.scale.type = parseScaleEstimator(s); },
                   "Scale of the photometric residuals: student_t (iterative, Kerl et al. 2013), mad, fixed.")
      .def_prop_rw("fixed_sigma", [](const AlignOptions& o) { return o.scale.fixed_sigma; },
                   [](AlignOptions& o, float s) { o.scale.fixed_sigma = s; })
      .def_prop_rw("selection", [](const AlignOptions& o) { return std::string(toString(o.selection)); },
                   [](AlignOptions& o, const std::string& s) { o.selection = parseSelectionRule(s); },
                   "Reference pixel selection: 'threshold' (|grad I| >= min_gradient / 2^level) or 'adaptive' "
                   "(per block, relative to the level's own gradients, with a point budget: selection_*).")
      .def_rw("min_gradient", &AlignOptions::min_gradient,
              "selection='threshold': minimum |grad I| per pixel at level 0, halved per level.")
      .def_rw("selection_block", &AlignOptions::selection_block,
              "selection='adaptive': block side in pixels of level 0 (level l: max(8, block / 2^l) of its own).")
      .def_rw("selection_block_factor", &AlignOptions::selection_block_factor,
              "selection='adaptive': block threshold = factor * block median |grad I| + floor * mean |grad I|.")
      .def_rw("selection_floor", &AlignOptions::selection_floor,
              "selection='adaptive': weight of the level's mean |grad I| in every block threshold (> 0).")
      .def_rw("selection_density", &AlignOptions::selection_density,
              "selection='adaptive': at most this fraction of each level's pixels are selected, (0, 1].")
      .def_prop_rw("brightness", [](const AlignOptions& o) { return std::string(toString(o.brightness)); },
                   [](AlignOptions& o, const std::string& s) { o.brightness = parseBrightness(s); },
                   "Brightness model of the photometric term: 'affine' estimates a gain and an offset, "
                   "I2 ~ gain I1 + offset, with the motion; 'none' assumes equal exposure; 'auto' is "
                   "'affine' on the pairs whose overlap shows an exposure change, 'none' on the others.")
      .def_rw("brightness_max_gain", &AlignOptions::brightness_max_gain,
              "Plausible gain range [1/max, max] (> 1); leaving it drops the brightness estimate.")
      .def_rw("brightness_auto_gain", &AlignOptions::brightness_auto_gain,
              "brightness='auto': the model is used when the standard deviations of the part of the scene both "
              "images see (coarsest level, initial pose) differ by this much in log (>= 0).")
      .def_rw("brightness_auto_mean", &AlignOptions::brightness_auto_mean,
              "brightness='auto': ... or when their mean intensities differ by this much (>= 0, in [0, 1] units).")
      .def_rw("geometric_weight", &AlignOptions::geometric_weight)
      .def_rw("joint_depth", &AlignOptions::joint_depth,
              "The combined photometric + depth error of DVO-SLAM (Kerl et al., IROS 2013): a bivariate "
              "Student-t over (r_I, r_Z) with a jointly estimated 2x2 scale, instead of geometric_weight.")
      .def_rw("joint_nu", &AlignOptions::joint_nu, "Degrees of freedom of the joint term's bivariate t.")
      .def_rw("joint_depth_points", &AlignOptions::joint_depth_points,
              "The joint term also evaluates the depth term's points (pixels with a depth gradient).")
      .def_rw("joint_depth_stride", &AlignOptions::joint_depth_stride,
              "The joint term's depth row on every k-th reference point only (>= 1); the other points "
              "count under the marginal t of their photometric row.")
      .def_rw("joint_max_depth_slope", &AlignOptions::joint_max_depth_slope,
              "No depth row where the current depth's slope |dZ/du| f / Z exceeds this (depth edges, "
              "grazing surfaces); 0: no limit.")
      .def_rw("joint_depth_information", &AlignOptions::joint_depth_information,
              "Factor in (0, 1] on the information of the joint term's depth row after its scale is "
              "estimated (spatially correlated depth errors).")
      .def_prop_rw("depth_weight", [](const AlignOptions& o) { return std::string(toString(o.depth_weight.type)); },
                   [](AlignOptions& o, const std::string& s) {
                     setWeightFunction(o.depth_weight, s, "depth_weight", "depth_weight_param");
                   },
                   "Weight function of the depth term (as weight; depth_weight_param is its parameter).")
      .def_prop_rw("depth_weight_param", [](const AlignOptions& o) { return o.depth_weight.param; },
                   [](AlignOptions& o, float p) {
                     setWeightParam(o.depth_weight, p, "depth_weight_param", "depth_weight");
                   },
                   "Parameter of depth_weight (as weight_param).")
      .def_prop_rw("depth_scale_estimator", [](const AlignOptions& o) { return std::string(toString(o.depth_scale.type)); },
                   [](AlignOptions& o, const std::string& s) { o.depth_scale.type = parseScaleEstimator(s); })
      .def_prop_rw("prior_information", [](const AlignOptions& o) { return o.prior_information; },
                   [](AlignOptions& o, nb::handle h) {
                     nb::object np = nb::module_::import_("numpy");
                     AnyArray a = nb::cast<AnyArray>(np.attr("asarray")(h, "dtype"_a = "float64"));
                     if (a.ndim() == 1 || (a.ndim() == 0))
                       o.prior_information = Matrix6d(
                           (a.ndim() == 0 ? Vector6d::Constant(nb::cast<double>(h)) : fixedMatrix<6, 1>(h, "prior_information"))
                               .asDiagonal());
                     else
                       o.prior_information = fixedMatrix<6, 6>(h, "prior_information");
                   },
                   "Information (inverse covariance) of the Gaussian motion prior, 6x6 or its diagonal, in "
                   "[v; w] order (1/m^2, 1/rad^2); zero = no prior.")
      .def_rw("min_residuals", &AlignOptions::min_residuals)
      .def_rw("min_valid_ratio", &AlignOptions::min_valid_ratio)
      .def_rw("inlier_threshold", &AlignOptions::inlier_threshold)
      .def_rw("min_inlier_ratio", &AlignOptions::min_inlier_ratio)
      .def_rw("max_translation", &AlignOptions::max_translation)
      .def_rw("max_rotation", &AlignOptions::max_rotation)
      .def_rw("degenerate_threshold", &AlignOptions::degenerate_threshold)
      .def_rw("covariance_window", &AlignOptions::covariance_window)
      .def("validate", &AlignOptions::validate)
      .def("__copy__", [](const AlignOptions& o) { return AlignOptions(o); })
      .def("__deepcopy__", [](const AlignOptions& o, nb::handle) { return AlignOptions(o); }, "memo"_a)
      .def("__repr__", &optionsRepr);

  // ---------------------------------------------------------------- Result
  nb::class_<LevelStatistics>(m, "LevelStatistics")
      .def_ro("level", &LevelStatistics::level)
      .def_ro("iterations", &LevelStatistics::iterations)
      .def_ro("points", &LevelStatistics::points)
      .def_ro("residuals", &LevelStatistics::residuals)
      .def_ro("depth_residuals", &LevelStatistics::depth_residuals)
      .def_ro("initial_cost", &LevelStatistics::initial_cost)
      .def_ro("final_cost", &LevelStatistics::final_cost)
      .def_ro("sigma", &LevelStatistics::sigma)
      .def_ro("depth_sigma", &LevelStatistics::depth_sigma)
      .def_ro("skipped", &LevelStatistics::skipped)
      .def_ro("costs", &LevelStatistics::costs, "Cost at each iteration before its step (scale held fixed).")
      .def_ro("step_norms", &LevelStatistics::step_norms, "Norm of each step tried.")
      .def("__repr__", [](const LevelStatistics& s) {
        std::ostringstream os;
        os << "LevelStatistics(level=" << s.level << ", iterations=" << s.iterations << ", points=" << s.points
           << ", residuals=" << s.residuals << ", sigma=" << s.sigma << (s.skipped ? ", skipped=True" : "") << ")";
        return os.str();
      });

  nb::class_<AlignResult>(m, "AlignResult")
      .def_prop_ro("T_cur_ref", [](const AlignResult& r) { return r.T_cur_ref.matrix(); },
                   "4x4 transform mapping points of the reference camera into the current camera.")
      .def_ro("covariance", &AlignResult::covariance,
              "6x6 covariance of delta in T_true = T_cur_ref @ exp(delta), [v; w] order.")
      .def_ro("covariance_left", &AlignResult::covariance_left,
              "6x6 covariance of delta in T_true = exp(delta) @ T_cur_ref (Adj(T) cov Adj(T)^T).")
      .def_ro("information", &AlignResult::information)
      .def_ro("ok", &AlignResult::ok, "True only for a usable estimate (converged or out of iterations).")
      .def_prop_ro("status", [](const AlignResult& r) { return std::string(toString(r.status)); })
      .def_ro("iterations", &AlignResult::iterations)
      .def_ro("cost", &AlignResult::cost)
      .def_ro("valid_ratio", &AlignResult::valid_ratio)
      .def_ro("inlier_ratio", &AlignResult::inlier_ratio, "Share of residuals with |r| < inlier_threshold.")
      .def_ro("inflation", &AlignResult::inflation)
      .def_ro("gain", &AlignResult::gain, "Affine brightness at the estimate: I2(w(x)) ~ gain I1(x) + offset.")
      .def_ro("offset", &AlignResult::offset, "See gain (intensity in [0, 1]).")
      .def_prop_ro("brightness", [](const AlignResult& r) { return std::string(toString(r.brightness)); },
                   "off, estimated, ill_conditioned or out_of_range (the last two: dropped, gain 1, offset 0).")
      .def_ro("levels", &AlignResult::levels)
      .def("__repr__", [](const AlignResult& r) {
        std::ostringstream os;
        const Vector6d x = r.T_cur_ref.log();
        os << "AlignResult(ok=" << (r.ok ? "True" : "False") << ", status='" << toString(r.status)
           << "', iterations=" << r.iterations << ", valid_ratio=" << fmt(r.valid_ratio) << ", xi=["
           << x.transpose() << "])";
        return os.str();
      });

  m.def("align",
        [](const RgbdFrame& reference, const RgbdFrame& current, std::optional<AlignOptions> options,
           nb::handle initial, nb::handle prior_mean) {
          const AlignOptions opt = options ? *options : AlignOptions();
          const SE3d T0 = initial.is_none() ? SE3d() : poseArgument(initial, "initial");
          std::optional<SE3d> pm;
          if (!prior_mean.is_none()) pm = poseArgument(prior_mean, "prior_mean");
          nb::gil_scoped_release release;
          return align(reference, current, opt, T0, pm ? &*pm : nullptr);
        },
        "reference"_a, "current"_a, "options"_a = nb::none(), "initial"_a = nb::none(), "prior_mean"_a = nb::none(),
        "Estimates T_cur_ref (reference camera -> current camera) by robust coarse-to-fine direct alignment. "
        "`initial` is the starting estimate and, unless `prior_mean` is given, the mean of the motion prior. "
        "`ok` says that the photometric tests passed (convergence, the inlier share); it does not compare the "
        "estimate with the current frame's depth: densevo.Odometry adds that check "
        "(densevo.depth_check.depth_agreement) and retries doubtful alignments from turned guesses.");

  m.def("_depth_agreement",
        [](const RgbdFrame& reference, const RgbdFrame& current, nb::handle T_cur_ref, int level, double tolerance,
           double tolerance_abs) {
          const Matrix4d T = fixedMatrix<4, 4>(T_cur_ref, "T_cur_ref");
          DepthAgreement d;
          {
            nb::gil_scoped_release release;
            d = depthAgreement(reference, current, T, level, tolerance, tolerance_abs);
          }
          return nb::make_tuple(d.share, d.compared);
        },
        "reference"_a, "current"_a, "T_cur_ref"_a, "level"_a, "tolerance"_a, "tolerance_abs"_a,
        "The depth check's share and count at one pyramid level (densevo.depth_check.depth_agreement "
        "documents the rule and is the public entry point).");
}
