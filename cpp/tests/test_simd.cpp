// Run-time kernel dispatch: the choice itself, and the AVX2/FMA kernels against the generic
// ones on the same frames (bit-identical where the kernels are documented to be, within float
// rounding for the texel lookups, within 1e-6 in the pose of an alignment).
#include "densevo/simd/dispatch.hpp"

#include "densevo/optim/accumulate.hpp"
#include "densevo/optim/align.hpp"
#include "densevo/optim/covariance.hpp"
#include "densevo/optim/residuals.hpp"
#include "densevo/optim/residuals_joint.hpp"
#include "densevo/robust/robust.hpp"

#include "test_scene.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <functional>
#include <limits>
#include <random>
#include <stdexcept>
#include <vector>

using namespace densevo;
using simd::KernelSet;
using Vector6d = Eigen::Matrix<double, 6, 1>;

namespace {

/// Runs f with the given kernels and restores the automatic choice afterwards.
template <class F>
auto withKernels(KernelSet set, F&& f) {
  simd::setKernels(set);
  struct Restore {
    ~Restore() { simd::setKernels("auto"); }
  } restore;
  return f();
}

#define SKIP_WITHOUT_AVX2()                                                                              \
  if (!simd::avx2Usable())                                                                               \
  GTEST_SKIP() << (simd::avx2Built() ? "this CPU cannot run the AVX2/FMA kernels (cpu: " + simd::cpuFeatures().names() + ")" \
                                     : std::string("built without the AVX2 kernels (DENSEVO_SIMD=OFF or not x86-64)"))

void setEnv(const char* name, const char* value) {
#ifdef _WIN32
  _putenv_s(name, value ? value : "");
#else
  if (value)
    setenv(name, value, 1);
  else
    unsetenv(name);
#endif
}

using test::bitIdentical;
using test::bitIdenticalVec;

/// A distorted camera (Kinect-like coefficients), so that frames are undistorted through the map.
PinholeCamera distortedCamera(int w, int h) {
  const PinholeCamera pin = test::testCamera(w, h);
  return PinholeCamera(pin.fx(), pin.fy(), pin.cx(), pin.cy(), w, h, Distortion{0.2624, -0.9531, -0.0054, 0.0026, 1.1633});
}

/// A rendered view as raw uint8 gray and uint16 depth (5000 per metre) with holes and a depth
/// step, so that every rule of the undistortion and of the depth downsampling is exercised.
struct RawView {
  int w, h;
  std::vector<std::uint8_t> gray;
  std::vector<std::uint16_t> depth;
  RawView(int width, int height, const SE3d& T_world_cam) : w(width), h(height) {
    Image<float> I, Z;
    test::BoxScene().render(test::testCamera(w, h), T_world_cam, I, Z, 1);
    gray.resize(static_cast<std::size_t>(w * h));
    depth.resize(static_cast<std::size_t>(w * h));
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x) {
        const std::size_t i = static_cast<std::size_t>(y * w + x);
        gray[i] = static_cast<std::uint8_t>(std::lround(255.f * I(x, y)));
        const bool hole = ((x / 9 + y / 7) % 11) == 0;
        const float z = Z(x, y) + (x > w / 2 ? 0.4f : 0.f);
        depth[i] = hole || !std::isfinite(z) ? 0 : static_cast<std::uint16_t>(std::lround(5000.f * z));
      }
  }
  std::unique_ptr<RgbdFrame> frame(const PinholeCamera& cam, const FrameOptions& opt = FrameOptions()) const {
    return std::make_unique<RgbdFrame>(cam, test::packedColor(gray.data(), w, h, 1),
                                       test::packedDepth(depth.data(), w, h), opt);
  }
};

const SE3d kViewA = SE3d::exp((Vector6d() << 0.05, -0.02, 0.1, 0.03, -0.05, 0.02).finished());
const SE3d kViewB = kViewA * SE3d::exp((Vector6d() << 0.012, -0.006, 0.01, 0.004, -0.007, 0.003).finished());

/// The residuals of both terms between two rendered views (level 0, the geometric points
/// included), evaluated per chunk as the alignment does (chunk k writes its residuals from
/// chunks.begin[k] on), with the generic kernels, so that later passes of both kernel sets get
/// the same input.
struct EvaluatedLevel {
  std::unique_ptr<RgbdFrame> ref, cur;
  LevelContext c;
  Chunks chunks;
  ResidualBuffer photometric, depth;
  std::vector<std::size_t> counts_p, counts_d;

  EvaluatedLevel() {
    static const RawView rv(320, 240, kViewA), cv(320, 240, kViewB);
    const PinholeCamera cam = test::testCamera(320, 240);
    ref = rv.frame(cam);
    cur = cv.frame(cam);
    c = test::levelContext(*ref, *cur, 0, {0.01f, true}, cam);
    const std::size_t n = c.ref->size();
    chunks.split(n);
    // Slightly off the true motion, so that the residuals are not all near zero.
    const SE3d T = kViewB.inverse() * kViewA * SE3d::exp((Vector6d() << 0.003, 0, -0.002, 0.001, 0, 0.002).finished());
    const Eigen::Matrix3f R = T.rotationMatrix().cast<float>();
    const Eigen::Vector3f t = T.translation().cast<float>();
    withKernels(KernelSet::kGeneric, [&] {
      photometric.reserve(n);
      depth.reserve(n);
      counts_p.assign(chunks.count, 0);
      counts_d.assign(chunks.count, 0);
      for (int k = 0; k < chunks.count; ++k) {
        counts_p[k] = PhotometricResidual().evaluate(c, R, t, chunks.begin[k], chunks.end[k], photometric, chunks.begin[k]);
        counts_d[k] = DepthResidual().evaluate(c, R, t, chunks.begin[k], chunks.end[k], depth, chunks.begin[k]);
      }
      return 0;
    });
  }
  std::size_t total(const std::vector<std::size_t>& counts) const {
    std::size_t s = 0;
    for (std::size_t x : counts) s += x;
    return s;
  }
};

bool bitIdentical(const NormalEquations& a, const NormalEquations& b) {
  return std::memcmp(a.H.data(), b.H.data(), sizeof(double) * 36) == 0 &&
         std::memcmp(a.b.data(), b.b.data(), sizeof(double) * 6) == 0 && a.count == b.count &&
         std::memcmp(&a.cost, &b.cost, sizeof(double)) == 0;
}

}  // namespace

// ------------------------------------------------------------------ the choice

TEST(Dispatch, NamesAndExplicitChoice) {
  EXPECT_STREQ(simd::kernelSetName(KernelSet::kGeneric), "generic");
  EXPECT_STREQ(simd::kernelSetName(KernelSet::kAvx2Fma), "avx2+fma");
  simd::setKernels(KernelSet::kGeneric);
  EXPECT_EQ(simd::activeKernels(), KernelSet::kGeneric);
  simd::setKernels("generic");
  EXPECT_EQ(simd::activeKernels(), KernelSet::kGeneric);
  EXPECT_THROW(simd::setKernels("avx3"), std::invalid_argument);
  EXPECT_EQ(simd::activeKernels(), KernelSet::kGeneric);  // unchanged by the bad name
  if (simd::avx2Usable()) {
    simd::setKernels("avx2+fma");
    EXPECT_EQ(simd::activeKernels(), KernelSet::kAvx2Fma);
  } else {
    EXPECT_THROW(simd::setKernels(KernelSet::kAvx2Fma), std::invalid_argument);
    EXPECT_EQ(simd::activeKernels(), KernelSet::kGeneric);
  }
  simd::setKernels("auto");
}

TEST(Dispatch, AutomaticChoiceFollowsTheCpuAndTheEnvironment) {
  const char* old = std::getenv("DENSEVO_KERNELS");
  const std::string saved = old ? old : "";
  setEnv("DENSEVO_KERNELS", "generic");
  simd::setKernels("auto");
  EXPECT_EQ(simd::activeKernels(), KernelSet::kGeneric);
  setEnv("DENSEVO_KERNELS", nullptr);
  simd::setKernels("auto");
  EXPECT_EQ(simd::activeKernels(), simd::avx2Usable() ? KernelSet::kAvx2Fma : KernelSet::kGeneric);
  setEnv("DENSEVO_KERNELS", old ? saved.c_str() : nullptr);
  simd::setKernels("auto");
}

TEST(Dispatch, CpuFeaturesAgreeWithTheCompilersDetection) {
  const simd::CpuFeatures& f = simd::cpuFeatures();
  EXPECT_EQ(simd::avx2Usable(), simd::avx2Built() && f.avx && f.avx2 && f.fma);
  // Every name listed is a feature that is present.
  EXPECT_EQ(f.names().find("avx2") != std::string::npos, f.avx2);
#if (defined(__x86_64__) || defined(_M_X64)) && (defined(__GNUC__) || defined(__clang__))
  // GCC's and Clang's own detection (cpuid, and xgetbv for the AVX state) as a second opinion.
  __builtin_cpu_init();
  EXPECT_EQ(f.avx, __builtin_cpu_supports("avx") != 0);
  EXPECT_EQ(f.avx2, __builtin_cpu_supports("avx2") != 0);
  EXPECT_EQ(f.fma, __builtin_cpu_supports("fma") != 0);
  EXPECT_EQ(f.sse42, __builtin_cpu_supports("sse4.2") != 0);
  EXPECT_FALSE(f.neon);
#elif defined(__aarch64__)
  EXPECT_TRUE(f.neon);
  EXPECT_FALSE(simd::avx2Usable());
  EXPECT_EQ(simd::activeKernels(), KernelSet::kGeneric);
#endif
}

// ------------------------------------------------------------------ AVX2 against generic

/// The selections compared on both kernel sets: the fixed threshold and the adaptive rule, with
/// and without the depth term's points, the adaptive one with and without its budget.
std::vector<SelectionParams> selectionsToCompare() {
  std::vector<SelectionParams> out{SelectionParams{0.02f, false}, SelectionParams{0.02f, true}};
  for (float density : {1.f, 0.1f})
    for (bool depth : {false, true}) {
      SelectionParams p = test::adaptiveSelection(density);
      p.depth_term = depth;
      out.push_back(p);
    }
  return out;
}

TEST(Kernels, FramePreparationIsBitIdenticalOnBothKernelSets) {
  SKIP_WITHOUT_AVX2();
  // 317: rows that are not a multiple of 8, so every kernel hands a remainder to the scalar code.
  for (int w : {320, 317}) {
    SCOPED_TRACE("width " + std::to_string(w));
    const RawView raw(w, 240, kViewA);
    // finest_level 1: the distorted frame resamples level 1 straight from the raw images
    // (undistortToHalf), the pinhole one halves them (halfFromInput).
    for (const PinholeCamera& cam : {distortedCamera(w, 240), test::testCamera(w, 240)}) {
      for (int finest : {0, 1}) {
        SCOPED_TRACE(std::string(cam.hasDistortion() ? "distorted" : "pinhole") + ", finest_level " +
                     std::to_string(finest));
        FrameOptions opt;
        opt.finest_level = finest;
        auto g = withKernels(KernelSet::kGeneric, [&] { return raw.frame(cam, opt); });
        auto a = withKernels(KernelSet::kAvx2Fma, [&] { return raw.frame(cam, opt); });
        EXPECT_EQ(g->validDepthRatio(), a->validDepthRatio());
        for (int l = finest; l < g->maxLevels(); ++l) {
          SCOPED_TRACE("level " + std::to_string(l));
          // Levels, gradients and points are built lazily: build each under its own kernels.
          for (KernelSet set : {KernelSet::kGeneric, KernelSet::kAvx2Fma}) {
            const RgbdFrame& f = set == KernelSet::kGeneric ? *g : *a;
            withKernels(set, [&] {
              f.depthGradient(l);
              f.intensityGradient(l);
              for (const SelectionParams& p : selectionsToCompare()) f.referencePoints(l, p);
              return 0;
            });
          }
          EXPECT_TRUE(bitIdentical(g->intensity(l), a->intensity(l)));
          EXPECT_TRUE(bitIdentical(g->depth(l), a->depth(l)));
          EXPECT_TRUE(bitIdentical(g->intensityGradient(l), a->intensityGradient(l)));
          EXPECT_TRUE(bitIdentical(g->depthGradient(l), a->depthGradient(l)));
          for (const SelectionParams& p : selectionsToCompare()) {
            const ReferencePoints& pg = g->referencePoints(l, p);
            const ReferencePoints& pa = a->referencePoints(l, p);
            EXPECT_TRUE(bitIdenticalVec(pg.x, pa.x) && bitIdenticalVec(pg.y, pa.y) && bitIdenticalVec(pg.z, pa.z) &&
                        bitIdenticalVec(pg.intensity, pa.intensity) && bitIdenticalVec(pg.u, pa.u) &&
                        bitIdenticalVec(pg.v, pa.v));
          }
        }
        // Not vacuous: valid and missing depth, and many selected points.
        EXPECT_GT(g->validDepthRatio(), 0.5f);
        EXPECT_LT(g->validDepthRatio(), 0.99f);
        EXPECT_GT(g->referencePoints(finest, {0.02f, false}).size(), 1000u);
        EXPECT_GT(g->referencePoints(finest, selectionsToCompare()[2]).size(), 1000u);
      }
    }
  }
}

TEST(Kernels, UndistortionAndDownsamplingAreBitIdenticalOnBothKernelSets) {
  SKIP_WITHOUT_AVX2();
  const int w = 317, h = 240;
  const RawView raw(w, h, kViewA);
  const PinholeCamera cam = distortedCamera(w, h);
  const UndistortMap& map = *cam.undistortMap();
  Image<float> gray(w, h), z(w, h);
  for (int i = 0; i < w * h; ++i) {
    gray.data()[i] = raw.gray[static_cast<std::size_t>(i)] / 255.f;
    z.data()[i] = raw.depth[static_cast<std::size_t>(i)] ? raw.depth[static_cast<std::size_t>(i)] / 5000.f
                                                         : std::numeric_limits<float>::quiet_NaN();
  }
  for (int threads : {1, 2}) {
    auto run = [&] {
      std::vector<Image<float>> out;
      out.push_back(undistortIntensity(gray.view(), map, threads));
      out.push_back(undistortDepth(z.view(), map, threads));
      out.push_back(downsampleDepth(z.view(), threads));
      out.push_back(downsampleDepth(out[1].view(), threads));
      return out;
    };
    const auto g = withKernels(KernelSet::kGeneric, run);
    const auto a = withKernels(KernelSet::kAvx2Fma, run);
    for (std::size_t k = 0; k < g.size(); ++k) {
      SCOPED_TRACE("output " + std::to_string(k) + ", threads " + std::to_string(threads));
      EXPECT_TRUE(bitIdentical(g[k], a[k]));
    }
    // Level 1 straight from the raw images (a map of half the size; odd width 317 / 2 = 158).
    auto half = [&] {
      std::vector<Image<float>> out(2);
      const std::size_t valid = undistortToHalf(gray.view(), z.view(), *cam.halfResolutionMap(), out[0], out[1], threads);
      return std::make_pair(valid, std::move(out));
    };
    const auto hg = withKernels(KernelSet::kGeneric, half);
    const auto ha = withKernels(KernelSet::kAvx2Fma, half);
    EXPECT_EQ(hg.first, ha.first);
    EXPECT_GT(hg.first, hg.second[1].size() / 2);  // not vacuous: mostly valid depth
    EXPECT_LT(hg.first, hg.second[1].size());      // and some missing
    EXPECT_TRUE(bitIdentical(hg.second[0], ha.second[0]));
    EXPECT_TRUE(bitIdentical(hg.second[1], ha.second[1]));
  }
}

TEST(Kernels, TexelLookupsAgreeToFloatRounding) {
  SKIP_WITHOUT_AVX2();
  const RawView rv(320, 240, kViewA), cv(320, 240, kViewB);
  const PinholeCamera cam = test::testCamera(320, 240);
  const auto ref = rv.frame(cam), cur = cv.frame(cam);
  const SE3d T = kViewB.inverse() * kViewA;  // T_cur_ref
  for (bool depth : {false, true}) {
    SCOPED_TRACE(depth ? "depth" : "photometric");
    const LevelContext c = test::levelContext(*ref, *cur, 0, {0.01f, depth}, cam);
    const std::size_t n = c.ref->size();
    auto evaluate = [&] {
      ResidualBuffer buf;
      buf.reserve(n);
      const Eigen::Matrix3f R = T.rotationMatrix().cast<float>();
      const Eigen::Vector3f t = T.translation().cast<float>();
      buf.count = depth ? DepthResidual().evaluate(c, R, t, 0, n, buf, 0) : PhotometricResidual().evaluate(c, R, t, 0, n, buf, 0);
      return buf;
    };
    const ResidualBuffer g = withKernels(KernelSet::kGeneric, evaluate);
    const ResidualBuffer a = withKernels(KernelSet::kAvx2Fma, evaluate);
    ASSERT_EQ(g.count, a.count);
    ASSERT_GT(g.count, n / 2);
    EXPECT_EQ(0, std::memcmp(g.point.data(), a.point.data(), g.count * sizeof(std::int32_t)));
    // One rounding of a * b + c instead of two: the texel values differ by a few units in the
    // last place, so each output differs by at most ~1e-6 of that output's largest magnitude
    // (residuals are differences and may cancel, so an element-wise relative bound would not do).
    auto maxAbs = [&](const std::vector<float>& v) {
      double m = 0;
      for (std::size_t k = 0; k < g.count; ++k) m = std::max(m, std::abs(double(v[k])));
      return m;
    };
    auto maxDiff = [&](const std::vector<float>& x, const std::vector<float>& y) {
      double m = 0;
      for (std::size_t k = 0; k < g.count; ++k) m = std::max(m, std::abs(double(x[k]) - double(y[k])));
      return m;
    };
    EXPECT_LT(maxDiff(g.r, a.r), 1e-5 * maxAbs(g.r));
    for (int d = 0; d < 6; ++d) EXPECT_LT(maxDiff(g.j[d], a.j[d]), 1e-5 * maxAbs(g.j[d])) << "column " << d;
    EXPECT_GT(maxDiff(g.r, a.r) + maxDiff(g.j[0], a.j[0]), 0.0) << "the two lookups are expected to round differently";
  }
}

TEST(Kernels, JointRowsAreTheSingleTermsRowsOnBothKernelSets) {
  // The joint kernel shares the single terms' warp, lookups and rows: on each kernel set, its
  // points are the photometric term's, its first row is the photometric one, and its second row
  // the depth term's where that term has the point and NaN (with a zero Jacobian) elsewhere
  // (within the rounding of a multiply-add, which a point's place in a group of eight may change).
  const RawView rv(320, 240, kViewA), cv(320, 240, kViewB);
  const PinholeCamera cam = test::testCamera(320, 240);
  const auto ref = rv.frame(cam), cur = cv.frame(cam);
  const SE3d T = kViewB.inverse() * kViewA;  // T_cur_ref
  const LevelContext c = test::levelContext(*ref, *cur, 0, {0.01f, false}, cam);
  const std::size_t n = c.ref->size();
  const Eigen::Matrix3f R = T.rotationMatrix().cast<float>();
  const Eigen::Vector3f t = T.translation().cast<float>();
  std::vector<KernelSet> sets{KernelSet::kGeneric};
  if (simd::avx2Usable()) sets.push_back(KernelSet::kAvx2Fma);
  for (KernelSet set : sets) {
    SCOPED_TRACE(simd::kernelSetName(set));
    ResidualBuffer photo, depth, j0, j1;
    for (ResidualBuffer* b : {&photo, &depth, &j0, &j1}) b->reserve(n);
    withKernels(set, [&] {
      photo.count = PhotometricResidual().evaluate(c, R, t, 0, n, photo, 0);
      depth.count = DepthResidual().evaluate(c, R, t, 0, n, depth, 0);
      ResidualBuffer* rows[2] = {&j0, &j1};
      j0.count = PhotometricDepthResidual().evaluateRows(c, R, t, 0, n, rows, 0);
      return 0;
    });
    std::vector<long> at_photo(n, -1), at_depth(n, -1);
    for (std::size_t k = 0; k < photo.count; ++k) at_photo[static_cast<std::size_t>(photo.point[k])] = static_cast<long>(k);
    for (std::size_t k = 0; k < depth.count; ++k) at_depth[static_cast<std::size_t>(depth.point[k])] = static_cast<long>(k);
    std::size_t both = 0;
    for (std::size_t i = 0; i < n; ++i) both += at_photo[i] >= 0 && at_depth[i] >= 0;
    ASSERT_EQ(j0.count, photo.count);
    ASSERT_GT(both, n / 2);
    ASSERT_LT(both, photo.count);  // not vacuous: some points have no depth where they land
    auto close = [](float x, float y, float scale) { return std::abs(double(x) - double(y)) <= 1e-5 * scale; };
    auto scaleOf = [](const std::vector<float>& v, std::size_t m) {
      double s = 0;
      for (std::size_t k = 0; k < m; ++k) s = std::max(s, std::abs(double(v[k])));
      return static_cast<float>(s);
    };
    float sp[7], sd[7];  // the largest magnitude of each output of the single terms
    sp[6] = scaleOf(photo.r, photo.count);
    sd[6] = scaleOf(depth.r, depth.count);
    for (int d = 0; d < 6; ++d) {
      sp[d] = scaleOf(photo.j[d], photo.count);
      sd[d] = scaleOf(depth.j[d], depth.count);
    }
    int bad = 0;
    for (std::size_t k = 0; k < j0.count; ++k) {
      const std::size_t i = static_cast<std::size_t>(j0.point[k]);
      ASSERT_EQ(j1.point[k], j0.point[k]);
      ASSERT_GE(at_photo[i], 0);
      if (k > 0) {
        ASSERT_LT(j0.point[k - 1], j0.point[k]);  // in the order of the points
      }
      const std::size_t a = static_cast<std::size_t>(at_photo[i]);
      bad += !close(j0.r[k], photo.r[a], sp[6]);
      for (int d = 0; d < 6; ++d) bad += !close(j0.j[d][k], photo.j[d][a], sp[d]);
      if (at_depth[i] < 0) {
        bad += !std::isnan(j1.r[k]);
        for (int d = 0; d < 6; ++d) bad += j1.j[d][k] != 0.f;
        continue;
      }
      const std::size_t b = static_cast<std::size_t>(at_depth[i]);
      bad += !close(j1.r[k], depth.r[b], sd[6]);
      for (int d = 0; d < 6; ++d) bad += !close(j1.j[d][k], depth.j[d][b], sd[d]);
    }
    EXPECT_EQ(bad, 0);
  }
}

TEST(Kernels, AlignmentPosesAgreeWithin1e6) {
  SKIP_WITHOUT_AVX2();
  const RawView rv(320, 240, kViewA), cv(320, 240, kViewB);
  for (const PinholeCamera& cam : {distortedCamera(320, 240), test::testCamera(320, 240)}) {
    for (double geometric : {0.0, 1.0}) {
      SCOPED_TRACE(std::string(cam.hasDistortion() ? "distorted" : "pinhole") + ", geometric weight " +
                   std::to_string(geometric));
      AlignOptions opt;
      opt.geometric_weight = geometric;
      auto run = [&] {
        const auto ref = rv.frame(cam), cur = cv.frame(cam);
        return align(*ref, *cur, opt);
      };
      const AlignResult g = withKernels(KernelSet::kGeneric, run);
      const AlignResult a = withKernels(KernelSet::kAvx2Fma, run);
      ASSERT_EQ(g.status, AlignStatus::Converged);
      ASSERT_EQ(a.status, AlignStatus::Converged);
      const Vector6d d = (g.T_cur_ref.inverse() * a.T_cur_ref).log();
      EXPECT_LT(d.norm(), 1e-6) << d.transpose();
      // The covariances: the texel lookups round differently, the rest is bit-identical.
      ASSERT_GT(g.covariance.trace(), 0.0);
      EXPECT_LT((g.covariance - a.covariance).cwiseAbs().maxCoeff(), 1e-4 * g.covariance.cwiseAbs().maxCoeff());
      // And the alignment found the motion, so that the comparison is of two real results (the
      // views are rendered without distortion: the distorted camera's frames are resampled
      // wrongly on purpose, to run the undistortion kernels, and its estimate is biased).
      const Vector6d e = ((kViewB.inverse() * kViewA).inverse() * g.T_cur_ref).log();
      EXPECT_LT(e.norm(), cam.hasDistortion() ? 2e-2 : 5e-3) << e.transpose();
    }
  }
}

TEST(Kernels, NormalEquationsAreBitIdenticalOnBothKernelSets) {
  SKIP_WITHOUT_AVX2();
  const EvaluatedLevel L;
  const RobustWeight weights[] = {RobustWeight::withDefaultParam(WeightFunction::StudentT),
                                  RobustWeight::withDefaultParam(WeightFunction::Huber),
                                  RobustWeight::withDefaultParam(WeightFunction::Tukey)};
  for (bool depth : {false, true}) {
    const ResidualBuffer& buf = depth ? L.depth : L.photometric;
    const std::vector<std::size_t>& counts = depth ? L.counts_d : L.counts_p;
    ASSERT_GT(L.total(counts), L.c.ref->size() / 3);
    for (const RobustWeight& weight : weights) {
      SCOPED_TRACE(std::string(depth ? "depth" : "photometric") + ", weight " + std::to_string(static_cast<int>(weight.type)));
      const float sigma = depth ? 0.02f : 0.05f;
      auto run = [&] {
        std::vector<NormalEquations> parts;
        return accumulateChunks(buf, L.chunks, counts.data(), sigma, weight, 0.7, parts);
      };
      const NormalEquations g = withKernels(KernelSet::kGeneric, run);
      const NormalEquations a = withKernels(KernelSet::kAvx2Fma, run);
      EXPECT_TRUE(bitIdentical(g, a)) << "generic\n" << g.H << "\navx2\n" << a.H;
      EXPECT_GT(g.H.trace(), 0.0);
      // And the blocked lanes are the normal equations: against a plain double sum (float
      // products summed in float lanes of blocks of 1024: well within 1e-4 of the largest entry).
      Eigen::Matrix<double, 6, 6> H = Eigen::Matrix<double, 6, 6>::Zero();
      const float inv = 1.f / sigma;
      for (int k = 0; k < L.chunks.count; ++k)
        for (std::size_t i = L.chunks.begin[k]; i < L.chunks.begin[k] + counts[k]; ++i) {
          Eigen::Matrix<double, 6, 1> J;
          for (int d = 0; d < 6; ++d) J(d) = buf.j[d][i];
          H += 0.7 * weight.weight(buf.r[i] * inv) * inv * inv * J * J.transpose();
        }
      EXPECT_LT((H - a.H).cwiseAbs().maxCoeff(), 1e-4 * H.cwiseAbs().maxCoeff());
    }
  }
}

TEST(Kernels, BrightnessResidualsAgreeAndTheirNormalEquationsAreBitIdentical) {
  SKIP_WITHOUT_AVX2();
  EvaluatedLevel L;
  LevelContext c = L.c;
  c.brightness = true;
  c.gain = 1.2f;
  c.offset = -0.03f;
  const SE3d T = kViewB.inverse() * kViewA * SE3d::exp((Vector6d() << 0.003, 0, -0.002, 0.001, 0, 0.002).finished());
  const Eigen::Matrix3f R = T.rotationMatrix().cast<float>();
  const Eigen::Vector3f t = T.translation().cast<float>();
  const std::size_t n = c.ref->size();
  auto evaluate = [&] {
    ResidualBuffer buf;
    buf.reserve(n, true);
    std::vector<std::size_t> counts(L.chunks.count);
    for (int k = 0; k < L.chunks.count; ++k)
      counts[k] = PhotometricResidual().evaluate(c, R, t, L.chunks.begin[k], L.chunks.end[k], buf, L.chunks.begin[k]);
    return std::make_pair(std::move(buf), counts);
  };
  const auto g = withKernels(KernelSet::kGeneric, evaluate);
  const auto a = withKernels(KernelSet::kAvx2Fma, evaluate);
  ASSERT_EQ(g.second, a.second);
  ASSERT_EQ(g.second, L.counts_p);  // the same points as without the model
  double max_r = 0, max_dr = 0;
  for (int k = 0; k < L.chunks.count; ++k)
    for (std::size_t i = L.chunks.begin[k]; i < L.chunks.begin[k] + g.second[k]; ++i) {
      ASSERT_EQ(g.first.point[i], a.first.point[i]);
      const float i1 = c.ref->intensity[g.first.point[i]];
      ASSERT_EQ(g.first.i1[i], i1);
      ASSERT_EQ(a.first.i1[i], i1);
      // The compensated residual: the plain one plus (gain - 1) I1 + offset.
      EXPECT_NEAR(g.first.r[i], L.photometric.r[i] + 0.2f * i1 - 0.03f, 2e-6f);
      max_r = std::max(max_r, std::abs(static_cast<double>(g.first.r[i])));
      max_dr = std::max(max_dr, std::abs(static_cast<double>(g.first.r[i]) - a.first.r[i]));
    }
  EXPECT_LT(max_dr, 1e-5 * max_r);
  // The normal equations with the brightness block: both kernel sets give the same bits, and
  // the block is the weighted sums of K = (I1, 1).
  const RobustWeight weight = RobustWeight::withDefaultParam(WeightFunction::StudentT);
  const float sigma = 0.05f;
  auto run = [&] {
    std::vector<NormalEquations> parts;
    return accumulateChunks(g.first, L.chunks, g.second.data(), sigma, weight, 0.7, parts, true);
  };
  const NormalEquations ng = withKernels(KernelSet::kGeneric, run);
  const NormalEquations na = withKernels(KernelSet::kAvx2Fma, run);
  EXPECT_TRUE(bitIdentical(ng, na));
  EXPECT_EQ(std::memcmp(ng.H_pa.data(), na.H_pa.data(), sizeof(double) * 12), 0);
  EXPECT_EQ(std::memcmp(ng.H_aa.data(), na.H_aa.data(), sizeof(double) * 4), 0);
  EXPECT_EQ(std::memcmp(ng.b_a.data(), na.b_a.data(), sizeof(double) * 2), 0);
  std::vector<NormalEquations> parts;
  const NormalEquations plain = accumulateChunks(g.first, L.chunks, g.second.data(), sigma, weight, 0.7, parts);
  EXPECT_TRUE(bitIdentical(plain, ng));  // the 6x6 part does not change
  Eigen::Matrix<double, 6, 2> Hpa = Eigen::Matrix<double, 6, 2>::Zero();
  Eigen::Matrix2d Haa = Eigen::Matrix2d::Zero();
  Eigen::Vector2d ba = Eigen::Vector2d::Zero();
  const float inv = 1.f / sigma;
  for (int k = 0; k < L.chunks.count; ++k)
    for (std::size_t i = L.chunks.begin[k]; i < L.chunks.begin[k] + g.second[k]; ++i) {
      Eigen::Matrix<double, 6, 1> J;
      for (int d = 0; d < 6; ++d) J(d) = g.first.j[d][i];
      const Eigen::Vector2d K(g.first.i1[i], 1.0);
      const double w = 0.7 * weight.weight(g.first.r[i] * inv) * inv * inv;
      Hpa += w * J * K.transpose();
      Haa += w * K * K.transpose();
      ba += w * g.first.r[i] * K;
    }
  EXPECT_LT((Hpa - na.H_pa).cwiseAbs().maxCoeff(), 1e-4 * Hpa.cwiseAbs().maxCoeff());
  EXPECT_LT((Haa - na.H_aa).cwiseAbs().maxCoeff(), 1e-4 * Haa.cwiseAbs().maxCoeff());
  EXPECT_LT((ba - na.b_a).cwiseAbs().maxCoeff(), 1e-4 * (std::abs(ba(0)) + std::abs(ba(1))) + 1e-9);
}

TEST(Kernels, AlignmentWithBrightnessAgreesWithin1e6) {
  SKIP_WITHOUT_AVX2();
  const RawView rv(320, 240, kViewA), cv(320, 240, kViewB);
  const PinholeCamera cam = test::testCamera(320, 240);
  AlignOptions opt;
  opt.brightness = Brightness::Affine;
  auto run = [&] {
    const auto ref = rv.frame(cam), cur = cv.frame(cam);
    return align(*ref, *cur, opt);
  };
  const AlignResult g = withKernels(KernelSet::kGeneric, run);
  const AlignResult a = withKernels(KernelSet::kAvx2Fma, run);
  ASSERT_TRUE(g.ok) << toString(g.status);
  ASSERT_TRUE(a.ok) << toString(a.status);
  ASSERT_EQ(g.brightness, BrightnessStatus::Estimated);
  ASSERT_EQ(a.brightness, BrightnessStatus::Estimated);
  EXPECT_LT((g.T_cur_ref.inverse() * a.T_cur_ref).log().norm(), 1e-6);
  EXPECT_NEAR(g.gain, a.gain, 1e-6);
  EXPECT_NEAR(g.offset, a.offset, 1e-6);
  EXPECT_NEAR(g.gain, 1.0, 0.02);  // the two views have the same exposure
}

TEST(Kernels, StudentTScalePassIsBitIdenticalOnBothKernelSets) {
  SKIP_WITHOUT_AVX2();
  const EvaluatedLevel L;
  for (bool depth : {false, true}) {
    SCOPED_TRACE(depth ? "depth" : "photometric");
    const ResidualBuffer& buf = depth ? L.depth : L.photometric;
    const std::size_t n = L.total(depth ? L.counts_d : L.counts_p);
    ASSERT_GT(n, 100u);
    // The first residuals of the buffer (chunk 0), plus one too large to square, and an odd
    // count so that the tail runs.
    std::vector<float> r(buf.r.begin(), buf.r.begin() + static_cast<std::ptrdiff_t>(std::min<std::size_t>(n, 1001)));
    r[3] = 1e25f;
    for (float inv_sigma : {1.f, 20.f, 300.f}) {
      const double g = withKernels(KernelSet::kGeneric, [&] { return studentTScalePass(r.data(), r.size(), inv_sigma, 5.f); });
      const double a = withKernels(KernelSet::kAvx2Fma, [&] { return studentTScalePass(r.data(), r.size(), inv_sigma, 5.f); });
      EXPECT_EQ(0, std::memcmp(&g, &a, sizeof(g))) << g << " " << a;
      EXPECT_GT(g, 1.0);  // the large residual alone contributes 1
      EXPECT_LT(g, static_cast<double>(r.size()) + 1e-9);
    }
  }
}

TEST(Kernels, BivariatePassesAreBitIdenticalOnBothKernelSets) {
  SKIP_WITHOUT_AVX2();
  for (int sparse : {0, 1}) {  // the depth row on most pairs, and on every fifth
  SCOPED_TRACE(sparse ? "sparse depth rows" : "dense depth rows");
  // Pairs of the joint term with t-like tails and a correlated depth row; 2500 pairs: more than
  // one block of 1024, and a tail that is not a multiple of 16.
  std::mt19937 rng(11);
  std::normal_distribution<float> g(0.f, 1.f);
  std::chi_squared_distribution<float> chi(5.f);
  const std::size_t n = 2500;
  std::vector<float> rI(n), rZ(n), JI[6], JZ[6];
  for (int k = 0; k < 6; ++k) {
    JI[k].resize(n);
    JZ[k].resize(n);
  }
  for (std::size_t i = 0; i < n; ++i) {
    const float s = std::sqrt(chi(rng) / 5.f), u = g(rng), v = g(rng);
    rI[i] = 0.03f * u / s;
    rZ[i] = (0.004f * u + 0.01f * v) / s;
    for (int k = 0; k < 6; ++k) {
      JI[k][i] = g(rng);
      JZ[k][i] = 0.1f * g(rng);
    }
    if (sparse ? i % 5 != 0 : i % 9 == 4) {  // no depth row (residuals_joint.hpp)
      rZ[i] = std::numeric_limits<float>::quiet_NaN();
      for (int k = 0; k < 6; ++k) JZ[k][i] = 0.f;
    }
  }
  BivariateScale S;
  S.ii = 9e-4;
  S.iz = 3e-5;
  S.zz = 1.2e-4;
  for (bool depth : {true, false}) {
    SCOPED_TRACE(depth ? "both rows" : "photometric row only");
    S.depth = depth;
    const Whitening W = whitening(S);
    const float* ji[6] = {JI[0].data(), JI[1].data(), JI[2].data(), JI[3].data(), JI[4].data(), JI[5].data()};
    const float* jz[6] = {JZ[0].data(), JZ[1].data(), JZ[2].data(), JZ[3].data(), JZ[4].data(), JZ[5].data()};
    auto run = [&] {
      struct Out {
        double sums[4];
        double cost;
        NormalEquations ne;
      } o;
      bivariateScalePass(rI.data(), rZ.data(), n, W, 5.f, o.sums);
      o.cost = bivariateCost(rI.data(), rZ.data(), n, W, 5.f, 0.7);
      accumulateBivariate(rI.data(), ji, rZ.data(), jz, n, W, 5.f, 0.7, o.ne);
      return o;
    };
    const auto go = withKernels(KernelSet::kGeneric, run);
    const auto ao = withKernels(KernelSet::kAvx2Fma, run);
    EXPECT_EQ(0, std::memcmp(go.sums, ao.sums, sizeof(go.sums)));
    EXPECT_EQ(0, std::memcmp(&go.cost, &ao.cost, sizeof(go.cost)));
    EXPECT_TRUE(bitIdentical(go.ne, ao.ne));
    // Not vacuous: the sums, the cost and the normal equations are those of real data.
    std::size_t counted = n;  // the pairs the scale pass counts: those with a depth row while it is used
    if (depth) counted = static_cast<std::size_t>(std::count_if(rZ.begin(), rZ.end(), [](float z) { return z == z; }));
    EXPECT_GT(go.sums[3], 0.5 * counted);
    EXPECT_LT(go.sums[3], 1.5 * counted);
    EXPECT_GT(go.cost, 0.0);
    EXPECT_GT(go.ne.H.diagonal().minCoeff(), 0.0);
  }
  }
}

TEST(Kernels, ScoreCovarianceIsBitIdenticalOnBothKernelSets) {
  SKIP_WITHOUT_AVX2();
  const EvaluatedLevel L;
  const ScoreTerm photometric{&L.photometric, L.counts_p.data(), 0.05f,
                              RobustWeight::withDefaultParam(WeightFunction::StudentT), 1.0};
  const ScoreTerm depth{&L.depth, L.counts_d.data(), 0.02f, RobustWeight::withDefaultParam(WeightFunction::Huber), 0.5};
  const float pending[6] = {1e-3f, -2e-3f, 5e-4f, 1e-3f, 0.f, -1e-3f};
  for (int terms = 1; terms <= 2; ++terms) {
    for (const float* step : {static_cast<const float*>(nullptr), pending}) {
      for (int radius : {1, 2, 5}) {
        SCOPED_TRACE(std::to_string(terms) + " term(s), radius " + std::to_string(radius) + (step ? ", pending step" : ""));
        std::vector<ScoreTerm> score_terms = {photometric};
        if (terms == 2) score_terms.push_back(depth);
        auto run = [&] {
          CovarianceWorkspace ws;
          return scoreCovariance(*L.c.ref, 320, 240, L.chunks, score_terms, step, radius, ws);
        };
        const Eigen::Matrix<double, 6, 6> g = withKernels(KernelSet::kGeneric, run);
        const Eigen::Matrix<double, 6, 6> a = withKernels(KernelSet::kAvx2Fma, run);
        EXPECT_EQ(0, std::memcmp(g.data(), a.data(), sizeof(double) * 36)) << "generic\n" << g << "\navx2\n" << a;
        EXPECT_GT(g.trace(), 0.0);
      }
    }
  }
}
