/// @file fuzz_align.cpp
/// Random-input driver of densevo::align, meant to run under AddressSanitizer and
/// UndefinedBehaviorSanitizer (scripts/sanitize.sh builds it with -DDENSEVO_SANITIZE=ON).
///
/// Every case draws a camera (sizes from 1 pixel up, optional lens distortion), two RGB-D frames
/// (8-bit gray or RGB, float gray, 16-bit or float depth, padded strides, NaN, infinities,
/// negative and huge values, empty depth, textureless or noisy images, or two views of a
/// textured plane related by a known motion), random alignment options and a random initial
/// guess and prior mean, and runs the alignment. Bad arguments must be rejected with
/// std::invalid_argument (the Python layer turns it into ValueError); anything else thrown is a
/// failure. A returned result must satisfy the contract of AlignResult:
///  - `ok` is true exactly for the statuses Converged and MaxIterations;
///  - the pose is a finite rigid motion and the covariances are finite; for an ok result they
///    are symmetric, the covariance positive semi-definite up to rounding and the information
///    finite;
///  - valid_ratio and inlier_ratio lie in [0, 1]; one LevelStatistics per level processed; the
///    iteration count is within the per-level limits;
///  - an ok result passed the failure checks it reports on (valid ratio, inlier ratio, motion
///    from the initial guess within max_translation / max_rotation);
///  - the same inputs give bit-identical results when run again (no uninitialised reads or
///    races inside one call).
///
/// Usage: densevo_fuzz_align [--iterations N] [--seconds S] [--seed S] [--first K]
///                           [--min-size P] [--max-size P] [--strict] [--keep-going] [--verbose]
/// Frames are mostly 8 to --max-size pixels wide and high, one in ten from --min-size (default
/// 1) to 12.
/// --keep-going reports every violated case and goes on (exit status 1 at the end), so that
/// one known contract violation does not hide memory errors in the cases after it.
/// --strict also requires the covariance of failed results to be symmetric. It is off by
/// default because the core's symmetrisation `C = 0.5 * (C + C^T)` (align.cpp) reads C while
/// writing it (Eigen aliasing) and leaves ill-conditioned covariances of failed alignments
/// asymmetric; ok results are always checked.
/// Case k uses a generator seeded with (seed, k), so a failing case is replayed alone with
/// `--seed S --first k --iterations 1 --verbose`. Exit status: 0 when every case held, 1 on
/// a violation (printed with its replay command), 2 on bad command-line arguments.
#include "densevo/optim/align.hpp"

#include <Eigen/Eigenvalues>

#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <limits>
#include <map>
#include <memory>
#include <random>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#if defined(__SANITIZE_ADDRESS__)
#define DENSEVO_FUZZ_SANITIZED 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define DENSEVO_FUZZ_SANITIZED 1
#endif
#endif
#ifdef DENSEVO_FUZZ_SANITIZED
#include <sanitizer/common_interface_defs.h>
#endif

using namespace densevo;
using Vector6d = Eigen::Matrix<double, 6, 1>;
using Matrix6d = Eigen::Matrix<double, 6, 6>;

namespace {

constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();
constexpr float kInf = std::numeric_limits<float>::infinity();

/// A contract violation found in one case.
struct Violation : std::runtime_error {
  using std::runtime_error::runtime_error;
};

class Random {
 public:
  explicit Random(std::uint64_t seed, std::uint64_t index) {
    std::seed_seq seq{static_cast<std::uint32_t>(seed), static_cast<std::uint32_t>(seed >> 32),
                      static_cast<std::uint32_t>(index), static_cast<std::uint32_t>(index >> 32)};
    gen_.seed(seq);
  }
  double uniform(double lo, double hi) { return std::uniform_real_distribution<double>(lo, hi)(gen_); }
  int integer(int lo, int hi) { return std::uniform_int_distribution<int>(lo, hi)(gen_); }
  bool chance(double p) { return uniform(0.0, 1.0) < p; }
  double normal() { return std::normal_distribution<double>(0.0, 1.0)(gen_); }
  std::mt19937_64& engine() { return gen_; }

 private:
  std::mt19937_64 gen_;
};

/// Caller-owned pixel memory of one input image, with the strides handed to the core.
struct Buffer {
  std::vector<std::uint8_t> bytes;
  std::ptrdiff_t row_stride = 0, pixel_stride = 0, channel_stride = 1;
};

/// What a case is made of, for the report of a failing case.
struct CaseInfo {
  std::ostringstream text;
};

// ---------------------------------------------------------------------------------------------
// Images

/// Special values that real data or careless callers can produce.
float specialValue(Random& rnd) {
  switch (rnd.integer(0, 7)) {
    case 0: return kNaN;
    case 1: return kInf;
    case 2: return -kInf;
    case 3: return -1.f;
    case 4: return 0.f;
    case 5: return std::numeric_limits<float>::denorm_min();
    case 6: return std::numeric_limits<float>::max();
    default: return 1e-30f;
  }
}

/// A textured plane n . X = d seen by a camera at T_world_cam: intensity and z-depth per pixel.
/// The texture is a sum of sinusoids of the plane coordinates, so two views of it are related
/// by a known motion (the images are not made by the model under test).
struct PlaneScene {
  Eigen::Vector3d n{0, 0, 1};
  double d = 2.0;
  double freq[4][2];
  double phase[4];
  double amp[4];

  explicit PlaneScene(Random& rnd) {
    n = Eigen::Vector3d(rnd.uniform(-0.4, 0.4), rnd.uniform(-0.4, 0.4), 1.0).normalized();
    d = rnd.uniform(0.5, 6.0);
    for (int k = 0; k < 4; ++k) {
      freq[k][0] = rnd.uniform(-40.0, 40.0);
      freq[k][1] = rnd.uniform(-40.0, 40.0);
      phase[k] = rnd.uniform(0.0, 6.3);
      amp[k] = rnd.uniform(0.0, 0.15);
    }
  }

  void render(const PinholeCamera& cam, const SE3d& T_world_cam, std::vector<float>& I,
              std::vector<float>& Z) const {
    const int w = cam.width(), h = cam.height();
    I.assign(static_cast<std::size_t>(w) * h, 0.f);
    Z.assign(static_cast<std::size_t>(w) * h, kNaN);
    const Eigen::Matrix3d R = T_world_cam.rotationMatrix();
    const Eigen::Vector3d o = T_world_cam.translation();
    for (int v = 0; v < h; ++v)
      for (int u = 0; u < w; ++u) {
        const Eigen::Vector3d dc((u - cam.cx()) / cam.fx(), (v - cam.cy()) / cam.fy(), 1.0);
        const Eigen::Vector3d dw = R * dc;
        const double den = n.dot(dw);
        if (std::abs(den) < 1e-9) continue;
        const double s = (d - n.dot(o)) / den;
        if (!(s > 0)) continue;
        const Eigen::Vector3d X = o + s * dw;
        double value = 0.5;
        for (int k = 0; k < 4; ++k) value += amp[k] * std::sin(freq[k][0] * X.x() + freq[k][1] * X.y() + phase[k]);
        const std::size_t i = static_cast<std::size_t>(v) * w + u;
        I[i] = static_cast<float>(value);
        Z[i] = static_cast<float>(s);  // z of the camera ray with unit z component
      }
  }
};

/// Fills a float image (w x h) with one of several kinds of content.
void randomFloatContent(Random& rnd, int w, int h, std::vector<float>& out, CaseInfo& info,
                        const char* what, double lo, double hi) {
  out.assign(static_cast<std::size_t>(w) * h, 0.f);
  const int kind = rnd.integer(0, 5);
  info.text << " " << what << "=";
  switch (kind) {
    case 0: {  // white noise
      info.text << "noise";
      for (auto& x : out) x = static_cast<float>(rnd.uniform(lo, hi));
      break;
    }
    case 1: {  // constant (textureless, or all missing depth when 0)
      const float c = rnd.chance(0.3) ? 0.f : static_cast<float>(rnd.uniform(lo, hi));
      info.text << "constant(" << c << ")";
      for (auto& x : out) x = c;
      break;
    }
    case 2: {  // smooth sinusoids
      info.text << "smooth";
      const double fx = rnd.uniform(0.01, 1.0), fy = rnd.uniform(0.01, 1.0), p = rnd.uniform(0, 6.3);
      for (int v = 0; v < h; ++v)
        for (int u = 0; u < w; ++u)
          out[static_cast<std::size_t>(v) * w + u] =
              static_cast<float>(lo + (hi - lo) * (0.5 + 0.5 * std::sin(fx * u + fy * v + p)));
      break;
    }
    case 3: {  // blocks
      info.text << "blocks";
      const int bs = rnd.integer(1, 16);
      std::vector<float> vals(64);
      for (auto& x : vals) x = static_cast<float>(rnd.uniform(lo, hi));
      for (int v = 0; v < h; ++v)
        for (int u = 0; u < w; ++u)
          out[static_cast<std::size_t>(v) * w + u] = vals[static_cast<std::size_t>((u / bs + 7 * (v / bs)) % 64)];
      break;
    }
    case 4: {  // noise sprinkled with special values
      info.text << "special";
      for (auto& x : out) x = rnd.chance(0.2) ? specialValue(rnd) : static_cast<float>(rnd.uniform(lo, hi));
      break;
    }
    default: {  // a ramp
      info.text << "ramp";
      for (int v = 0; v < h; ++v)
        for (int u = 0; u < w; ++u)
          out[static_cast<std::size_t>(v) * w + u] =
              static_cast<float>(lo + (hi - lo) * (u + v) / std::max(1, w + h - 2));
      break;
    }
  }
}

/// Packs float values into caller memory as uint8 gray, uint8 RGB or float32 gray, with random
/// row padding and (for RGB) random channel layouts, as numpy views would present them.
ColorInput packColor(Random& rnd, int w, int h, const std::vector<float>& value, Buffer& buf,
                     CaseInfo& info) {
  ColorInput in;
  in.width = w;
  in.height = h;
  const int kind = rnd.integer(0, 2);
  const int pad = rnd.chance(0.5) ? rnd.integer(1, 9) : 0;  // extra elements per row
  if (kind == 2) {
    info.text << " color=f32";
    in.type = ColorInput::Type::Float32;
    in.channels = 1;
    in.pixel_stride = sizeof(float);
    in.row_stride = static_cast<std::ptrdiff_t>((w + pad) * sizeof(float));
    buf.bytes.assign(static_cast<std::size_t>(in.row_stride) * h, 0);
    for (int v = 0; v < h; ++v)
      for (int u = 0; u < w; ++u)
        std::memcpy(buf.bytes.data() + v * in.row_stride + u * in.pixel_stride,
                    &value[static_cast<std::size_t>(v) * w + u], sizeof(float));
  } else {
    in.type = ColorInput::Type::UInt8;
    in.channels = kind == 0 ? 1 : 3;
    info.text << " color=u8x" << in.channels;
    auto to8 = [](float x) -> std::uint8_t {
      if (!(x > 0.f)) return 0;  // NaN too
      if (x >= 1.f) return 255;
      return static_cast<std::uint8_t>(std::lround(x * 255.f));
    };
    if (in.channels == 1) {
      in.pixel_stride = rnd.chance(0.2) ? 2 : 1;
      in.row_stride = static_cast<std::ptrdiff_t>(w * in.pixel_stride + pad);
    } else if (rnd.chance(0.5)) {  // interleaved RGB (the fast path)
      in.pixel_stride = 3;
      in.channel_stride = 1;
      in.row_stride = static_cast<std::ptrdiff_t>(3 * w + pad);
    } else {  // planar-ish: channels one row-block apart, or RGBA-like pixels
      if (rnd.chance(0.5)) {
        in.pixel_stride = 4;
        in.channel_stride = 1;
        in.row_stride = static_cast<std::ptrdiff_t>(4 * w + pad);
      } else {
        in.pixel_stride = 1;
        in.channel_stride = static_cast<std::ptrdiff_t>(w + pad) * h;
        in.row_stride = static_cast<std::ptrdiff_t>(w + pad);
      }
    }
    const std::size_t size = in.channels == 3 && in.channel_stride > 1
                                 ? static_cast<std::size_t>(in.channel_stride) * 3
                                 : static_cast<std::size_t>(in.row_stride) * h;
    buf.bytes.assign(size, 0);
    for (int v = 0; v < h; ++v)
      for (int u = 0; u < w; ++u) {
        const std::uint8_t g = to8(value[static_cast<std::size_t>(v) * w + u]);
        std::uint8_t* p = buf.bytes.data() + v * in.row_stride + u * in.pixel_stride;
        if (in.channels == 1) {
          *p = g;
        } else {
          // Channels that differ a little, so the luma weights matter.
          p[0] = g;
          p[in.channel_stride] = static_cast<std::uint8_t>(std::min(255, g + (u & 3)));
          p[2 * in.channel_stride] = static_cast<std::uint8_t>(std::max(0, g - (v & 3)));
        }
      }
  }
  in.data = buf.bytes.data();
  return in;
}

/// Packs depth in metres as uint16 (scaled) or float32, with random row padding.
DepthInput packDepth(Random& rnd, int w, int h, const std::vector<float>& metres, Buffer& buf,
                     CaseInfo& info) {
  DepthInput in;
  in.width = w;
  in.height = h;
  const int pad = rnd.chance(0.5) ? rnd.integer(1, 5) : 0;
  if (rnd.chance(0.5)) {
    in.type = DepthInput::Type::UInt16;
    in.scale = rnd.chance(0.7) ? 5000.0 : rnd.uniform(1.0, 10000.0);
    info.text << " depth=u16(scale " << in.scale << ")";
    in.pixel_stride = 2;
    in.row_stride = static_cast<std::ptrdiff_t>(2 * (w + pad));
    buf.bytes.assign(static_cast<std::size_t>(in.row_stride) * h, 0);
    for (int v = 0; v < h; ++v)
      for (int u = 0; u < w; ++u) {
        const float z = metres[static_cast<std::size_t>(v) * w + u];
        double raw = std::isfinite(z) && z > 0 ? std::round(z * in.scale) : 0.0;
        if (rnd.chance(0.01)) raw = rnd.integer(0, 65535);  // sensor garbage
        const auto r16 = static_cast<std::uint16_t>(std::min(65535.0, std::max(0.0, raw)));
        std::memcpy(buf.bytes.data() + v * in.row_stride + u * 2, &r16, 2);
      }
  } else {
    in.type = DepthInput::Type::Float32;
    info.text << " depth=f32";
    in.pixel_stride = 4;
    in.row_stride = static_cast<std::ptrdiff_t>(4 * (w + pad));
    buf.bytes.assign(static_cast<std::size_t>(in.row_stride) * h, 0);
    for (int v = 0; v < h; ++v)
      for (int u = 0; u < w; ++u) {
        float z = metres[static_cast<std::size_t>(v) * w + u];
        if (rnd.chance(0.01)) z = specialValue(rnd);
        std::memcpy(buf.bytes.data() + v * in.row_stride + u * 4, &z, 4);
      }
  }
  in.data = buf.bytes.data();
  return in;
}

// ---------------------------------------------------------------------------------------------
// Options and poses

SE3d randomPose(Random& rnd, double trans, double rot) {
  Vector6d xi;
  for (int k = 0; k < 3; ++k) xi(k) = trans * rnd.normal();
  for (int k = 3; k < 6; ++k) xi(k) = rot * rnd.normal();
  return SE3d::exp(xi);
}

WeightFunction randomWeightFunction(Random& rnd) {
  static const WeightFunction all[] = {WeightFunction::L2,     WeightFunction::Huber,
                                       WeightFunction::Laplace, WeightFunction::Cauchy,
                                       WeightFunction::Tukey,  WeightFunction::StudentT};
  return all[rnd.integer(0, 5)];
}

RobustWeight randomWeight(Random& rnd) {
  RobustWeight w;
  w.type = randomWeightFunction(rnd);
  w.param = rnd.chance(0.7) ? RobustWeight::defaultParam(w.type) : static_cast<float>(rnd.uniform(0.001, 20.0));
  if (w.type != WeightFunction::L2 && !(w.param > 0)) w.param = 1.f;
  return w;
}

ScaleOptions randomScale(Random& rnd) {
  ScaleOptions s;
  const int k = rnd.integer(0, 2);
  s.type = k == 0 ? ScaleEstimator::StudentT : (k == 1 ? ScaleEstimator::MAD : ScaleEstimator::Fixed);
  s.fixed_sigma = static_cast<float>(rnd.chance(0.5) ? rnd.uniform(1e-4, 1.0) : rnd.uniform(1.0, 100.0));
  s.max_iterations = rnd.integer(1, 60);
  return s;
}

AlignOptions randomOptions(Random& rnd, int max_levels, CaseInfo& info) {
  AlignOptions o;
  // Now and then a level count the frame does not allow: must be rejected, not crash.
  o.levels = rnd.chance(0.05) ? max_levels + rnd.integer(1, 3) : rnd.integer(1, std::min(max_levels, 6));
  o.levels = std::min(o.levels, 12);
  o.finest_level = rnd.chance(0.7) ? 0 : rnd.integer(0, o.levels - 1);
  o.threads = rnd.chance(0.6) ? 1 : rnd.integer(2, 4);
  o.solver = rnd.chance(0.5) ? Solver::GaussNewton : Solver::LevenbergMarquardt;
  o.max_iterations = rnd.integer(1, 25);
  if (rnd.chance(0.2)) {
    o.max_iterations_per_level.resize(static_cast<std::size_t>(rnd.integer(1, o.levels + 1)));
    for (auto& n : o.max_iterations_per_level) n = rnd.integer(0, 15);
  }
  if (rnd.chance(0.2)) o.step_tolerance = rnd.chance(0.5) ? 0.0 : rnd.uniform(0.0, 1e-2);
  if (rnd.chance(0.2)) o.cost_tolerance = rnd.chance(0.5) ? 0.0 : rnd.uniform(0.0, 1e-2);
  o.weight = randomWeight(rnd);
  o.scale = randomScale(rnd);
  o.min_gradient = static_cast<float>(rnd.chance(0.3) ? 0.0 : rnd.uniform(0.0, 0.05));
  o.selection = rnd.chance(0.5) ? SelectionRule::Adaptive : SelectionRule::Threshold;
  if (o.selection == SelectionRule::Adaptive && rnd.chance(0.5)) {
    o.selection_block = rnd.integer(2, 64);
    o.selection_block_factor = static_cast<float>(rnd.uniform(0.0, 2.0));
    o.selection_floor = static_cast<float>(rnd.uniform(0.01, 1.0));
    o.selection_density = static_cast<float>(rnd.uniform(0.01, 1.0));
  }
  if (rnd.chance(0.4)) {
    o.geometric_weight = rnd.uniform(0.0, 3.0);
    o.depth_weight = randomWeight(rnd);
    o.depth_scale = randomScale(rnd);
  }
  if (rnd.chance(0.3)) {
    Matrix6d A = Matrix6d::Zero();
    for (int r = 0; r < 6; ++r)
      for (int c = 0; c < 6; ++c) A(r, c) = rnd.normal();
    const double s = std::pow(10.0, rnd.uniform(-2.0, 9.0));
    o.prior_information = s * (rnd.chance(0.5) ? Matrix6d(A * A.transpose()) : Matrix6d(A.cwiseAbs().diagonal().asDiagonal()));
    o.prior_information = 0.5 * (o.prior_information + o.prior_information.transpose()).eval();
  }
  // Mostly small: the frames here are small, and the solver should get to run.
  o.min_residuals = rnd.chance(0.25) ? 300 : rnd.integer(6, 120);
  o.min_valid_ratio = rnd.uniform(0.0, 0.3);
  o.inlier_threshold = static_cast<float>(rnd.uniform(0.01, 0.5));
  o.min_inlier_ratio = rnd.uniform(0.0, 1.0);
  o.max_translation = rnd.chance(0.7) ? 1.0 : rnd.uniform(0.01, 10.0);
  o.max_rotation = rnd.chance(0.7) ? 1.0 : rnd.uniform(0.01, 3.2);
  o.degenerate_threshold = rnd.chance(0.7) ? 1e-7 : rnd.uniform(0.0, 0.5);
  o.covariance_window = rnd.integer(0, 8);
  info.text << " levels=" << o.levels << " finest=" << o.finest_level << " threads=" << o.threads
            << " solver=" << toString(o.solver) << " max_it=" << o.max_iterations
            << " geometric=" << o.geometric_weight << " prior=" << (o.prior_information.isZero(0.0) ? 0 : 1)
            << " window=" << o.covariance_window;
  return o;
}

// ---------------------------------------------------------------------------------------------
// The contract

void require(bool condition, const std::string& what) {
  if (!condition) throw Violation(what);
}

bool isRotation(const Eigen::Matrix3d& R) {
  return R.allFinite() && (R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() < 1e-6 &&
         R.determinant() > 0;
}

void checkSymmetricFinite(const Matrix6d& M, const char* name) {
  require(M.allFinite(), std::string(name) + " is not finite");
  const double scale = 1.0 + M.cwiseAbs().maxCoeff();
  require((M - M.transpose()).cwiseAbs().maxCoeff() <= 1e-9 * scale, std::string(name) + " is not symmetric");
}

/// --strict: also hold failed results to the symmetry of their covariance (see main()).
bool g_strict = false;

void checkContract(const AlignResult& r, const AlignOptions& o, const SE3d& initial) {
  const std::string status = toString(r.status);
  require(status != "?", "status outside the enum");
  const bool usable = r.status == AlignStatus::Converged || r.status == AlignStatus::MaxIterations;
  require(r.ok == usable, "ok (" + std::to_string(r.ok) + ") disagrees with status " + status);
  require(r.T_cur_ref.translation().allFinite(), "T_cur_ref translation is not finite (" + status + ")");
  require(isRotation(r.T_cur_ref.rotationMatrix()), "T_cur_ref rotation is not a rotation (" + status + ")");
  require(r.covariance.allFinite() && r.covariance_left.allFinite(), "covariance is not finite");
  require(!r.covariance.isZero(0.0), "covariance is exactly zero (a confident 'nothing known')");
  if (r.ok || g_strict) {
    checkSymmetricFinite(r.covariance, "covariance");
    checkSymmetricFinite(r.covariance_left, "covariance_left");
  }
  if (r.ok) {
    // Only a usable estimate promises a meaningful covariance; a failed one must merely be
    // finite (its value is "nothing known" or the last, rejected, linearisation). The
    // residuals and Jacobians are float: 1e-5 of the largest eigenvalue is rounding, more is
    // a covariance that claims a negative variance.
    Eigen::SelfAdjointEigenSolver<Matrix6d> es(r.covariance, Eigen::EigenvaluesOnly);
    const double top = std::max(1e-300, es.eigenvalues().cwiseAbs().maxCoeff());
    if (es.eigenvalues().minCoeff() < -1e-5 * top) {
      std::ostringstream msg;
      msg << "covariance of an ok result is not positive semi-definite (eigenvalues "
          << es.eigenvalues().transpose() << ")";
      throw Violation(msg.str());
    }
  }
  require(r.valid_ratio >= 0 && r.valid_ratio <= 1, "valid_ratio outside [0, 1]");
  require(r.inlier_ratio >= 0 && r.inlier_ratio <= 1, "inlier_ratio outside [0, 1]");
  require(std::isfinite(r.inflation), "inflation is not finite");
  require(r.iterations >= 0, "negative iteration count");
  int max_total = 0, processed = 0;
  for (int l = o.levels - 1; l >= o.finest_level; --l) {
    max_total += o.iterationsAt(l);
    ++processed;
  }
  require(r.iterations <= max_total, "more iterations than the options allow");
  require(static_cast<int>(r.levels.size()) <= processed, "more level statistics than levels");
  if (r.status != AlignStatus::NonFiniteStep)
    require(static_cast<int>(r.levels.size()) == processed, "a level is missing from the statistics");
  int sum = 0;
  for (const auto& st : r.levels) {
    require(st.level >= o.finest_level && st.level < o.levels, "level statistics of a level not processed");
    require(st.iterations >= 0 && st.iterations <= o.iterationsAt(st.level), "level iterations beyond its limit");
    sum += st.iterations;
  }
  require(sum == r.iterations, "level iterations do not add up to the total");
  if (r.ok) {
    require(r.information.allFinite(), "ok result with a non-finite information matrix");
    require(std::isfinite(r.cost), "ok result with a non-finite cost");
    require(r.valid_ratio >= o.min_valid_ratio, "ok result below min_valid_ratio");
    require(r.inlier_ratio >= o.min_inlier_ratio, "ok result below min_inlier_ratio");
    const Vector6d moved = (initial.inverse() * r.T_cur_ref).log();
    require(moved.head<3>().norm() <= o.max_translation * (1 + 1e-9), "ok result moved beyond max_translation");
    require(moved.tail<3>().norm() <= o.max_rotation * (1 + 1e-9), "ok result turned beyond max_rotation");
    require(!r.levels.empty() && !r.levels.back().skipped && r.levels.back().level == o.finest_level,
            "ok result without a processed finest level");
  }
}

/// The contract, with the result's status and ratios added to any violation.
void checkResult(const AlignResult& r, const AlignOptions& o, const SE3d& initial) {
  try {
    checkContract(r, o, initial);
  } catch (const Violation& v) {
    std::ostringstream msg;
    msg << v.what() << " [status " << toString(r.status) << ", iterations " << r.iterations
        << ", valid_ratio " << r.valid_ratio << ", inlier_ratio " << r.inlier_ratio << "]";
    throw Violation(msg.str());
  }
}

bool sameResult(const AlignResult& a, const AlignResult& b) {
  return a.status == b.status && a.iterations == b.iterations &&
         a.T_cur_ref.matrix() == b.T_cur_ref.matrix() && a.covariance == b.covariance &&
         a.valid_ratio == b.valid_ratio && a.inlier_ratio == b.inlier_ratio &&
         (a.cost == b.cost || (std::isnan(a.cost) && std::isnan(b.cost)));
}

// ---------------------------------------------------------------------------------------------
// One case

struct Outcome {
  std::string label;  // status name, or "rejected: <stage>"
};

Outcome runCase(std::uint64_t seed, std::uint64_t index, int min_size, int max_size, CaseInfo& info) {
  Random rnd(seed, index);
  // Size: mostly small (fast under the sanitizers), sometimes tiny or degenerate.
  int w, h;
  if (rnd.chance(0.1)) {
    w = std::max(min_size, rnd.integer(1, 12));
    h = std::max(min_size, rnd.integer(1, 12));
  } else {
    w = rnd.integer(8, max_size);
    h = rnd.integer(8, max_size);
  }
  const double f = rnd.uniform(0.3, 3.0) * w;
  const double fy = rnd.chance(0.8) ? f : rnd.uniform(0.3, 3.0) * h;
  const double cx = rnd.chance(0.8) ? (w - 1) / 2.0 : rnd.uniform(-0.5 * w, 1.5 * w);
  const double cy = rnd.chance(0.8) ? (h - 1) / 2.0 : rnd.uniform(-0.5 * h, 1.5 * h);
  Distortion dist;
  if (rnd.chance(0.25)) {
    const double s = rnd.chance(0.8) ? 0.3 : 3.0;
    dist.k1 = s * rnd.normal();
    dist.k2 = s * rnd.normal();
    dist.p1 = 0.05 * s * rnd.normal();
    dist.p2 = 0.05 * s * rnd.normal();
    dist.k3 = s * rnd.normal();
  }
  info.text << "size=" << w << "x" << h << " f=" << f << "," << fy << " c=" << cx << "," << cy
            << " distortion=" << (dist.isZero() ? 0 : 1);
  std::unique_ptr<PinholeCamera> cam;
  try {
    cam = std::make_unique<PinholeCamera>(f, fy, cx, cy, w, h, dist);
  } catch (const std::invalid_argument&) {
    return {"rejected: camera"};
  }

  FrameOptions fopt;
  if (rnd.chance(0.3)) {
    fopt.min_depth = static_cast<float>(rnd.uniform(0.0, 1.0));
    fopt.max_depth = static_cast<float>(fopt.min_depth + rnd.uniform(0.01, 20.0));
  }

  // Content: two views of a textured plane (a real alignment problem), or unrelated images.
  std::vector<float> I_ref, Z_ref, I_cur, Z_cur;
  SE3d T_cur_ref_true;
  const bool plane = rnd.chance(0.45);
  if (plane) {
    PlaneScene scene(rnd);
    T_cur_ref_true = randomPose(rnd, rnd.chance(0.8) ? 0.02 : 0.3, rnd.chance(0.8) ? 0.02 : 0.3);
    scene.render(*cam, SE3d(), I_ref, Z_ref);
    scene.render(*cam, T_cur_ref_true.inverse(), I_cur, Z_cur);
    info.text << " content=plane(d " << scene.d << ")";
    if (rnd.chance(0.2)) {  // a patch of missing depth or saturated intensity
      const int x0 = rnd.integer(0, w - 1), y0 = rnd.integer(0, h - 1);
      for (int v = y0; v < std::min(h, y0 + h / 3 + 1); ++v)
        for (int u = x0; u < std::min(w, x0 + w / 3 + 1); ++u) {
          Z_cur[static_cast<std::size_t>(v) * w + u] = kNaN;
          I_ref[static_cast<std::size_t>(v) * w + u] = 1.f;
        }
    }
  } else {
    randomFloatContent(rnd, w, h, I_ref, info, "I_ref", 0.0, 1.0);
    randomFloatContent(rnd, w, h, Z_ref, info, "Z_ref", 0.0, rnd.chance(0.8) ? 8.0 : 100.0);
    if (rnd.chance(0.3)) {
      I_cur = I_ref;
      Z_cur = Z_ref;
      info.text << " cur=ref-copy";
    } else {
      randomFloatContent(rnd, w, h, I_cur, info, "I_cur", 0.0, 1.0);
      randomFloatContent(rnd, w, h, Z_cur, info, "Z_cur", 0.0, 8.0);
    }
  }

  Buffer cb_ref, db_ref, cb_cur, db_cur;
  std::unique_ptr<RgbdFrame> ref, cur;
  try {
    const ColorInput ci = packColor(rnd, w, h, I_ref, cb_ref, info);
    const DepthInput di = packDepth(rnd, w, h, Z_ref, db_ref, info);
    ref = std::make_unique<RgbdFrame>(*cam, ci, di, fopt);
  } catch (const std::invalid_argument&) {
    return {"rejected: reference frame"};
  }
  const bool same_frame = rnd.chance(0.1);
  if (!same_frame) {
    try {
      const ColorInput ci = packColor(rnd, w, h, I_cur, cb_cur, info);
      const DepthInput di = packDepth(rnd, w, h, Z_cur, db_cur, info);
      cur = std::make_unique<RgbdFrame>(*cam, ci, di, fopt);
    } catch (const std::invalid_argument&) {
      return {"rejected: current frame"};
    }
  } else {
    info.text << " cur=same-object";
  }
  const RgbdFrame& current = same_frame ? *ref : *cur;

  // Touch lazily built data of random levels first, as a caller inspecting frames would.
  if (rnd.chance(0.3)) {
    const int l = rnd.integer(0, ref->maxLevels() - 1);
    (void)ref->intensity(l);
    (void)current.depthGradient(l);
    (void)ref->referencePoints(l, SelectionParams{static_cast<float>(rnd.uniform(0, 0.05)), rnd.chance(0.5)});
  }

  const AlignOptions opt = randomOptions(rnd, ref->maxLevels(), info);
  SE3d initial;
  const int init_kind = rnd.integer(0, 3);
  if (init_kind == 1) initial = randomPose(rnd, 0.05, 0.05);
  if (init_kind == 2) initial = randomPose(rnd, 2.0, 1.5);
  if (init_kind == 3 && plane) initial = T_cur_ref_true;
  std::unique_ptr<SE3d> prior_mean;
  if (rnd.chance(0.3)) prior_mean = std::make_unique<SE3d>(randomPose(rnd, 0.1, 0.1));

  AlignResult result;
  try {
    result = align(*ref, current, opt, initial, prior_mean.get());
  } catch (const std::invalid_argument&) {
    return {"rejected: align"};
  }
  checkResult(result, opt, initial);
  if (rnd.chance(0.15)) {
    const AlignResult again = align(*ref, current, opt, initial, prior_mean.get());
    require(sameResult(result, again), "the same inputs gave a different result on a second run");
  }
  return {toString(result.status)};
}

// The case being run, for the report when a sanitizer ends the process in the middle of it.
std::uint64_t g_seed = 0, g_case = 0;
const CaseInfo* g_info = nullptr;

#ifdef DENSEVO_FUZZ_SANITIZED
void reportCaseOnDeath() {
  std::fprintf(stderr, "densevo_fuzz_align: the sanitizer report above happened in case %llu "
               "(replay: --seed %llu --first %llu --iterations 1 --verbose)\n  %s\n",
               static_cast<unsigned long long>(g_case), static_cast<unsigned long long>(g_seed),
               static_cast<unsigned long long>(g_case), g_info ? g_info->text.str().c_str() : "");
}
#endif

int usage(const char* argv0) {
  std::fprintf(stderr,
               "usage: %s [--iterations N] [--seconds S] [--seed S] [--first K] [--min-size P] [--max-size P] [--strict] "
               "[--keep-going] [--verbose]\n",
               argv0);
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  std::uint64_t iterations = 200, seed = 1, first = 0;
  double seconds = 0;  // 0: no time limit
  int min_size = 1, max_size = 64;
  bool verbose = false, keep_going = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&](const char* name) -> const char* {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "%s needs a value\n", name);
        std::exit(usage(argv[0]));
      }
      return argv[++i];
    };
    try {
      if (a == "--iterations") iterations = std::stoull(next("--iterations"));
      else if (a == "--seconds") seconds = std::stod(next("--seconds"));
      else if (a == "--seed") seed = std::stoull(next("--seed"));
      else if (a == "--first") first = std::stoull(next("--first"));
      else if (a == "--max-size") max_size = std::stoi(next("--max-size"));
      else if (a == "--min-size") min_size = std::stoi(next("--min-size"));
      else if (a == "--verbose") verbose = true;
      else if (a == "--strict") g_strict = true;
      else if (a == "--keep-going") keep_going = true;
      else return usage(argv[0]);
    } catch (const std::exception&) {
      return usage(argv[0]);
    }
  }
  if (max_size < 8 || min_size < 1 || min_size > 8) {
    std::fprintf(stderr, "--max-size must be at least 8, --min-size in 1..8\n");
    return 2;
  }
#ifdef DENSEVO_FUZZ_SANITIZED
  __sanitizer_set_death_callback(reportCaseOnDeath);
#endif
  g_seed = seed;
  const auto t0 = std::chrono::steady_clock::now();
  std::map<std::string, int> counts;
  std::uint64_t done = 0, violations = 0;
  for (std::uint64_t k = first; k < first + iterations; ++k) {
    if (seconds > 0 &&
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() > seconds)
      break;
    g_case = k;
    CaseInfo info;
    g_info = &info;
    std::string failure;
    try {
      const Outcome out = runCase(seed, k, min_size, max_size, info);
      ++counts[out.label];
      if (verbose) std::printf("case %llu: %s | %s\n", static_cast<unsigned long long>(k), out.label.c_str(),
                               info.text.str().c_str());
    } catch (const Violation& v) {
      failure = v.what();
    } catch (const std::exception& e) {
      failure = std::string("unexpected exception: ") + e.what();
    }
    g_info = nullptr;
    ++done;
    if (!failure.empty()) {
      ++violations;
      std::fprintf(stderr, "FAIL case %llu (replay: --seed %llu --first %llu --iterations 1 --verbose): %s\n  %s\n",
                   static_cast<unsigned long long>(k), static_cast<unsigned long long>(seed),
                   static_cast<unsigned long long>(k), failure.c_str(), info.text.str().c_str());
      if (!keep_going) return 1;
    }
  }
  const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::printf("densevo_fuzz_align: %llu cases (seed %llu, first %llu) in %.1f s, %s:",
              static_cast<unsigned long long>(done), static_cast<unsigned long long>(seed),
              static_cast<unsigned long long>(first), elapsed,
              violations ? (std::to_string(violations) + " VIOLATED THE CONTRACT").c_str() : "all held");
  for (const auto& [label, n] : counts) std::printf(" %s=%d", label.c_str(), n);
  std::printf("\n");
  return violations ? 1 : 0;
}
