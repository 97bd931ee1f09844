// Conversions, pyramid operations, gradients, bilinear interpolation and the RgbdFrame.
#include "densevo/image/pyramid.hpp"
#include "densevo/odometry/frame.hpp"

#include "numdiff.hpp"
#include "test_scene.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <string>
#include <vector>

using namespace densevo;

TEST(Pyramid, IntensityWeightsAreBt601) {
  const std::uint8_t rgb[12] = {255, 0, 0, 0, 255, 0, 0, 0, 255, 10, 20, 30};
  ColorInput in;
  in.data = rgb;
  in.width = 4;
  in.height = 1;
  in.channels = 3;
  in.row_stride = 12;
  in.pixel_stride = 3;
  const Image<float> I = intensityFromColor(in);
  EXPECT_NEAR(I(0, 0), 0.299f, 1e-6);
  EXPECT_NEAR(I(1, 0), 0.587f, 1e-6);
  EXPECT_NEAR(I(2, 0), 0.114f, 1e-6);
  EXPECT_NEAR(I(3, 0), (0.299f * 10 + 0.587f * 20 + 0.114f * 30) / 255.f, 1e-6);
  // Strided (e.g. a channel-last view with padding) gives the same values.
  const std::uint8_t padded[16] = {255, 0, 0, 99, 0, 255, 0, 99, 0, 0, 255, 99, 10, 20, 30, 99};
  in.data = padded;
  in.row_stride = 16;
  in.pixel_stride = 4;
  const Image<float> J = intensityFromColor(in);
  for (int x = 0; x < 4; ++x) EXPECT_FLOAT_EQ(I(x, 0), J(x, 0));
}

TEST(Pyramid, DepthConversionMarksMissing) {
  const std::uint16_t raw[5] = {0, 5000, 100, 65535, 10000};
  DepthInput in;
  in.data = raw;
  in.width = 5;
  in.height = 1;
  in.row_stride = 10;
  in.pixel_stride = 2;
  in.scale = 5000.0;
  const Image<float> Z = depthFromInput(in, 0.1f, 10.f);
  EXPECT_TRUE(std::isnan(Z(0, 0)));   // 0 = missing
  EXPECT_FLOAT_EQ(Z(1, 0), 1.0f);
  EXPECT_TRUE(std::isnan(Z(2, 0)));   // 0.02 m < min_depth
  EXPECT_TRUE(std::isnan(Z(3, 0)));   // 13.1 m > max_depth
  EXPECT_FLOAT_EQ(Z(4, 0), 2.0f);
  const float f[3] = {NAN, 1.5f, -1.f};
  in.type = DepthInput::Type::Float32;
  in.data = f;
  in.width = 3;
  in.row_stride = 12;
  in.pixel_stride = 4;
  const Image<float> Zf = depthFromInput(in, 0.1f, 10.f);
  EXPECT_TRUE(std::isnan(Zf(0, 0)));
  EXPECT_FLOAT_EQ(Zf(1, 0), 1.5f);
  EXPECT_TRUE(std::isnan(Zf(2, 0)));
}

TEST(Pyramid, DepthDownsamplingNeverAveragesValidWithMissing) {
  Image<float> Z(4, 4, NAN);
  // Block (0,0): three valid equal depths and a hole -> their depth.
  Z(0, 0) = 1.f, Z(1, 0) = 1.f, Z(0, 1) = 1.f;
  // Block (1,0): foreground and background -> the foreground (nearest), never a blend.
  Z(2, 0) = 1.f, Z(3, 0) = 2.f;
  // Block (0,1): all missing -> missing. Block (1,1): all valid and close -> their mean.
  Z(2, 2) = 2.0f, Z(3, 2) = 2.02f, Z(2, 3) = 2.01f, Z(3, 3) = 2.03f;
  const Image<float> D = downsampleDepth(Z.view());
  ASSERT_EQ(D.width(), 2);
  EXPECT_FLOAT_EQ(D(0, 0), 1.f);
  EXPECT_FLOAT_EQ(D(1, 0), 1.f);
  EXPECT_TRUE(std::isnan(D(0, 1)));
  EXPECT_NEAR(D(1, 1), 2.015f, 1e-6);
}

TEST(Pyramid, IntensityDownsamplingAverages2x2) {
  Image<float> I(5, 3);
  for (int y = 0; y < 3; ++y)
    for (int x = 0; x < 5; ++x) I(x, y) = static_cast<float>(x + 10 * y);
  const Image<float> D = downsampleIntensity(I.view());
  ASSERT_EQ(D.width(), 2);  // floor(5/2)
  ASSERT_EQ(D.height(), 1);
  EXPECT_FLOAT_EQ(D(0, 0), (0 + 1 + 10 + 11) / 4.f);
  EXPECT_FLOAT_EQ(D(1, 0), (2 + 3 + 12 + 13) / 4.f);
}

TEST(Pyramid, GradientsOfARampAndNaNPropagation) {
  Image<float> I(8, 6);
  for (int y = 0; y < 6; ++y)
    for (int x = 0; x < 8; ++x) I(x, y) = 0.5f * x - 0.25f * y;
  const Image<Texel4> G = valueAndGradient(I.view());
  for (int y = 1; y < 5; ++y)
    for (int x = 1; x < 7; ++x) {
      EXPECT_FLOAT_EQ(G(x, y).c[0], I(x, y));
      EXPECT_FLOAT_EQ(G(x, y).c[1], 0.5f);
      EXPECT_FLOAT_EQ(G(x, y).c[2], -0.25f);
    }
  EXPECT_EQ(G(0, 2).c[1], 0.f);  // border: zero gradient
  I(4, 3) = NAN;
  const Image<Texel4> H = valueAndGradient(I.view());
  EXPECT_TRUE(std::isnan(H(3, 3).c[1]));
  EXPECT_TRUE(std::isnan(H(4, 2).c[2]));
  EXPECT_FALSE(std::isnan(H(3, 3).c[2]));
}

TEST(Pyramid, BilinearInterpolationAndItsGradient) {
  Image<float> I(6, 5);
  for (int y = 0; y < 5; ++y)
    for (int x = 0; x < 6; ++x) I(x, y) = std::sin(0.7f * x) + std::cos(0.4f * y) + 0.1f * x * y;
  const ImageView<const float> v = I.view();
  EXPECT_FLOAT_EQ(interpolateBilinear(v, 2.f, 3.f), I(2, 3));
  for (const Eigen::Vector2d& p : {Eigen::Vector2d(1.3, 2.6), Eigen::Vector2d(3.71, 0.22), Eigen::Vector2d(4.5, 3.5)}) {
    float dx, dy;
    const float val = interpolateBilinearWithGradient(v, static_cast<float>(p.x()), static_cast<float>(p.y()), &dx, &dy);
    EXPECT_FLOAT_EQ(val, interpolateBilinear(v, static_cast<float>(p.x()), static_cast<float>(p.y())));
    auto f = [&](const Eigen::Vector2d& q) {
      Eigen::Matrix<double, 1, 1> r;
      r(0) = interpolateBilinear(v, static_cast<float>(q.x()), static_cast<float>(q.y()));
      return r;
    };
    Eigen::Matrix<double, 1, 2> J;
    J << dx, dy;
    test::expectJacobianNear(J, test::numericalJacobian(f, p, 1e-3), 2e-3, "bilinear gradient");
    // The 4-channel lookup agrees with the scalar one.
    Image<Texel4> T4(6, 5);
    for (int y = 0; y < 5; ++y)
      for (int x = 0; x < 6; ++x) T4(x, y) = Texel4{{I(x, y), 2 * I(x, y), 0.f, 1.f}};
    float out[4];
    interpolateBilinear4(T4.view(), static_cast<float>(p.x()), static_cast<float>(p.y()), out);
    EXPECT_NEAR(out[0], val, 1e-6);
    EXPECT_NEAR(out[1], 2 * val, 1e-5);
    EXPECT_NEAR(out[3], 1.f, 1e-6);
  }
}

TEST(Frame, ValidatesSizesAndBuildsLevelsOnce) {
  const PinholeCamera cam = test::testCamera(160, 120);
  Image<float> I(160, 120, 0.5f), Z(160, 120, 1.f), Zs(80, 120, 1.f);
  EXPECT_THROW(test::makeFrame(cam, I, Zs), std::invalid_argument);
  const PinholeCamera other = test::testCamera(320, 240);
  EXPECT_THROW(test::makeFrame(other, I, Z), std::invalid_argument);
  auto f = test::makeFrame(cam, I, Z);
  EXPECT_FLOAT_EQ(f->validDepthRatio(), 1.f);
  EXPECT_EQ(f->maxLevels(), 4);  // 160x120 ... 20x15; 10x7 would be smaller than 8x8
  const Image<float>* a = &f->intensity(3);
  const Image<float>* b = &f->intensity(3);
  EXPECT_EQ(a, b);  // kept, not rebuilt
  EXPECT_EQ(f->intensity(3).width(), 20);
  EXPECT_THROW(f->intensity(7), std::invalid_argument);
  // A textureless frame has no reference points with gradient.
  EXPECT_EQ(f->referencePoints(0, {0.01f, false}).size(), 0u);
  // Geometric-only pixels are kept on every other row and column: about a quarter.
  EXPECT_GT(f->referencePoints(0, {0.01f, true}).size(), 4000u);
  EXPECT_LT(f->referencePoints(0, {0.01f, true}).size(), 5000u);
}

TEST(Pyramid, BinomialSmoothingKernel) {
  Image<float> I(7, 5, 0.f);
  I(3, 2) = 16.f;
  const Image<float> S = smoothBinomial(I.view());
  const float expected[3][3] = {{1, 2, 1}, {2, 4, 2}, {1, 2, 1}};
  double sum = 0;
  for (int y = 0; y < 5; ++y)
    for (int x = 0; x < 7; ++x) {
      const bool inside = std::abs(x - 3) <= 1 && std::abs(y - 2) <= 1;
      EXPECT_FLOAT_EQ(S(x, y), inside ? expected[y - 1][x - 2] : 0.f) << x << "," << y;
      sum += S(x, y);
    }
  EXPECT_DOUBLE_EQ(sum, 16.0);
  Image<float> C(6, 4, 0.3f);
  const Image<float> SC = smoothBinomial(C.view());
  for (std::size_t i = 0; i < SC.size(); ++i) EXPECT_FLOAT_EQ(SC.data()[i], 0.3f);  // borders replicate
}

// ------------------------------------------------------------------ threads and fused passes

namespace {

using test::bitIdentical;
using test::bitIdenticalVec;

bool samePoints(const ReferencePoints& a, const ReferencePoints& b) {
  return bitIdenticalVec(a.x, b.x) && bitIdenticalVec(a.y, b.y) && bitIdenticalVec(a.z, b.z) &&
         bitIdenticalVec(a.intensity, b.intensity) && bitIdenticalVec(a.u, b.u) && bitIdenticalVec(a.v, b.v);
}

/// A rendered 320x240 view as raw camera data: uint8 RGB (three different channels) and uint16
/// depth at 5000 units per metre with holes, so conversion, depth validity and the depth
/// discontinuity rules of undistortion are all exercised.
struct RawFrame {
  int w = 320, h = 240;
  std::vector<std::uint8_t> rgb;
  std::vector<std::uint16_t> depth;
  RawFrame() {
    const PinholeCamera pin = test::testCamera(w, h);
    Image<float> I, Z;
    test::BoxScene().render(pin, SE3d::exp((Eigen::Matrix<double, 6, 1>() << 0.05, -0.02, 0.1, 0.03, -0.05, 0.02).finished()), I, Z, 1);
    rgb.resize(static_cast<std::size_t>(3 * w * h));
    depth.resize(static_cast<std::size_t>(w * h));
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x) {
        const std::size_t i = static_cast<std::size_t>(y * w + x);
        const float v = I(x, y);
        rgb[3 * i] = static_cast<std::uint8_t>(std::lround(255.f * v));
        rgb[3 * i + 1] = static_cast<std::uint8_t>(std::lround(255.f * (1.f - v)));
        rgb[3 * i + 2] = static_cast<std::uint8_t>((x * 7 + y * 3) & 255);
        const bool hole = ((x / 9 + y / 7) % 11) == 0;  // scattered missing depth
        const float z = Z(x, y) + (x > w / 2 ? 0.5f : 0.f);  // a depth discontinuity
        depth[i] = hole || !std::isfinite(z) ? 0 : static_cast<std::uint16_t>(std::lround(5000.f * z));
      }
  }
  ColorInput color() const { return test::packedColor(rgb.data(), w, h, 3); }
  DepthInput depthInput() const { return test::packedDepth(depth.data(), w, h); }
};

PinholeCamera distortedCamera(int w, int h) {
  const PinholeCamera pin = test::testCamera(w, h);
  return PinholeCamera(pin.fx(), pin.fy(), pin.cx(), pin.cy(), w, h, Distortion{0.2624, -0.9531, -0.0054, 0.0026, 1.1633});
}

}  // namespace

TEST(FrameThreads, EveryLevelIsBitIdenticalForAnyThreadCount) {
  const RawFrame raw;
  const PinholeCamera cam = distortedCamera(raw.w, raw.h);
  ASSERT_TRUE(cam.undistortMap() != nullptr);
  for (bool smooth : {false, true}) {
    FrameOptions o1;
    o1.smooth = smooth;
    const RgbdFrame f1(cam, raw.color(), raw.depthInput(), o1);
    for (int threads : {2, 3}) {
      FrameOptions on = o1;
      on.threads = threads;
      const RgbdFrame fn(cam, raw.color(), raw.depthInput(), on);
      EXPECT_EQ(f1.validDepthRatio(), fn.validDepthRatio());
      for (int l = 0; l < f1.maxLevels(); ++l) {
        SCOPED_TRACE("threads " + std::to_string(threads) + " level " + std::to_string(l));
        EXPECT_TRUE(bitIdentical(f1.intensity(l), fn.intensity(l)));
        EXPECT_TRUE(bitIdentical(f1.depth(l), fn.depth(l)));
        EXPECT_TRUE(bitIdentical(f1.intensityGradient(l), fn.intensityGradient(l)));
        EXPECT_TRUE(bitIdentical(f1.depthGradient(l), fn.depthGradient(l)));
        for (const SelectionParams p : {SelectionParams{0.02f, false}, SelectionParams{0.02f, true}})
          EXPECT_TRUE(samePoints(f1.referencePoints(l, p), fn.referencePoints(l, p)));
      }
    }
    // Not a vacuous comparison: the frame has valid and missing depth and selected points.
    EXPECT_GT(f1.validDepthRatio(), 0.5f);
    EXPECT_LT(f1.validDepthRatio(), 0.99f);
    EXPECT_GT(f1.referencePoints(0, {0.02f, false}).size(), 1000u);
  }
}

TEST(FrameThreads, FusedUndistortionEqualsConvertThenUndistort) {
  const RawFrame raw;
  const PinholeCamera cam = distortedCamera(raw.w, raw.h);
  const UndistortMap& map = *cam.undistortMap();
  const Image<float> gray = intensityFromColor(raw.color());
  const Image<float> I_ref = undistortIntensity(gray.view(), map);
  // uint16 packed, float32 packed (with out-of-range values) and a strided uint16 view.
  const Image<float> z_float = depthFromInput(raw.depthInput(), 0.f, 1e9f);
  std::vector<float> zf(z_float.data(), z_float.data() + z_float.size());
  zf[5] = -1.f;
  zf[7] = std::numeric_limits<float>::infinity();
  DepthInput dfl;
  dfl.type = DepthInput::Type::Float32;
  dfl.data = zf.data();
  dfl.width = raw.w;
  dfl.height = raw.h;
  dfl.row_stride = 4 * raw.w;
  dfl.pixel_stride = 4;
  std::vector<std::uint16_t> padded(static_cast<std::size_t>(2 * raw.w * raw.h), 7);
  for (std::size_t i = 0; i < raw.depth.size(); ++i) padded[2 * i] = raw.depth[i];
  DepthInput dst = raw.depthInput();
  dst.data = padded.data();
  dst.row_stride = 4 * raw.w;
  dst.pixel_stride = 4;
  for (const DepthInput& di : {raw.depthInput(), dfl, dst}) {
    const Image<float> Z_ref = undistortDepth(depthFromInput(di, 0.3f, 4.f).view(), map);
    std::size_t valid_ref = 0;
    for (std::size_t i = 0; i < Z_ref.size(); ++i) valid_ref += std::isnan(Z_ref.data()[i]) ? 0 : 1;
    EXPECT_GT(valid_ref, Z_ref.size() / 4);
    EXPECT_LT(valid_ref, Z_ref.size());
    for (int threads : {1, 2}) {
      Image<float> I, Z;
      const std::size_t valid = undistortFrame(gray.view(), di, map, 0.3f, 4.f, I, Z, threads);
      EXPECT_TRUE(bitIdentical(I, I_ref));
      EXPECT_TRUE(bitIdentical(Z, Z_ref));
      EXPECT_EQ(valid, valid_ref);
      EXPECT_EQ(valid, countValid(Z.view(), threads));
    }
  }
  Image<float> I, Z;
  const Image<float> small(10, 10, 0.f);
  EXPECT_THROW(undistortFrame(small.view(), raw.depthInput(), map, 0.3f, 4.f, I, Z), std::invalid_argument);
}

TEST(FrameThreads, ParallelPassesEqualSerialOnes) {
  const RawFrame raw;
  const Image<float> I = intensityFromColor(raw.color());
  const Image<float> Z = depthFromInput(raw.depthInput(), 0.1f, 10.f);
  for (int threads : {2, 5}) {
    EXPECT_TRUE(bitIdentical(intensityFromColor(raw.color(), threads), I));
    EXPECT_TRUE(bitIdentical(depthFromInput(raw.depthInput(), 0.1f, 10.f, threads), Z));
    EXPECT_TRUE(bitIdentical(smoothBinomial(I.view(), threads), smoothBinomial(I.view())));
    EXPECT_TRUE(bitIdentical(downsampleIntensity(I.view(), threads), downsampleIntensity(I.view())));
    EXPECT_TRUE(bitIdentical(downsampleDepth(Z.view(), threads), downsampleDepth(Z.view())));
    EXPECT_TRUE(bitIdentical(valueAndGradient(Z.view(), threads), valueAndGradient(Z.view())));
  }
}

TEST(FrameThreads, ReferenceSelectionEqualsAPlainScan) {
  const RawFrame raw;
  const Image<float> I_full = intensityFromColor(raw.color());
  const Image<float> Z_full = depthFromInput(raw.depthInput(), 0.1f, 10.f);
  // Widths whose inner run (w - 2) is a multiple of 8 and two that are not, so the packed
  // pass of the selection ends on a partial group of pixels.
  for (int w : {raw.w, 317, 203}) {
    SCOPED_TRACE("width " + std::to_string(w));
    const int h = raw.h;
    Image<float> I(w, h), Z(w, h);
    for (int v = 0; v < h; ++v)
      for (int u = 0; u < w; ++u) {
        I(u, v) = I_full(u, v);
        Z(u, v) = Z_full(u, v);
      }
    const PinholeCamera cam = test::testCamera(w, h);
    for (const SelectionParams p : {SelectionParams{0.03f, false}, SelectionParams{0.03f, true}, SelectionParams{0.f, false}}) {
      // The selection rule written out pixel by pixel, appending as it goes.
      ReferencePoints ref;
      for (int v = 1; v < h - 1; ++v)
        for (int u = 1; u < w - 1; ++u) {
          const float z = Z(u, v);
          if (std::isnan(z)) continue;
          const float gx = 0.5f * (I(u + 1, v) - I(u - 1, v));
          const float gy = 0.5f * (I(u, v + 1) - I(u, v - 1));
          bool keep = gx * gx + gy * gy >= p.min_gradient * p.min_gradient;
          if (!keep && p.depth_term && u % 2 == 0 && v % 2 == 0)
            keep = std::isfinite(Z(u + 1, v) - Z(u - 1, v)) && std::isfinite(Z(u, v + 1) - Z(u, v - 1));
          if (!keep) continue;
          ref.x.push_back((static_cast<float>(u) - static_cast<float>(cam.cx())) * static_cast<float>(1.0 / cam.fx()) * z);
          ref.y.push_back((static_cast<float>(v) - static_cast<float>(cam.cy())) * static_cast<float>(1.0 / cam.fy()) * z);
          ref.z.push_back(z);
          ref.intensity.push_back(I(u, v));
          ref.u.push_back(u);
          ref.v.push_back(v);
        }
      EXPECT_GT(ref.size(), 1000u);
      for (int threads : {1, 2, 7}) {
        SCOPED_TRACE("threads " + std::to_string(threads));
        EXPECT_TRUE(samePoints(selectReferencePoints(I.view(), Z.view(), cam, p, threads), ref));
      }
    }
  }
}

TEST(FrameThreads, OptionsAndErrorsDoNotDependOnThreads) {
  FrameOptions o;
  o.threads = 0;
  EXPECT_THROW(o.validate(), std::invalid_argument);
  o.threads = 257;
  EXPECT_THROW(o.validate(), std::invalid_argument);
  o.threads = 256;
  EXPECT_NO_THROW(o.validate());
  // The error names the first non-finite intensity in raster order, as a serial scan would.
  Image<float> I(320, 240, 0.5f);
  I(10, 200) = NAN;
  I(300, 100) = INFINITY;
  ColorInput ci;
  ci.type = ColorInput::Type::Float32;
  ci.data = reinterpret_cast<const std::uint8_t*>(I.data());
  ci.width = 320;
  ci.height = 240;
  ci.row_stride = 320 * 4;
  ci.pixel_stride = 4;
  for (int threads : {1, 2, 4}) {
    try {
      intensityFromColor(ci, threads);
      ADD_FAILURE() << "no exception";
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find("at (300, 100)"), std::string::npos) << e.what();
    }
  }
}

// The undistortion's vector path (8 pixels per step where the whole group lies inside the raw
// image) must give exactly the documented per-pixel rules; the reference here is written from
// the map's fields with the same operations in the same order.
TEST(Undistortion, EveryPixelFollowsTheBilinearAndNearestRules) {
  const RawFrame raw;
  const PinholeCamera cam = distortedCamera(raw.w, raw.h);
  const UndistortMap& map = *cam.undistortMap();
  const Image<float> gray = intensityFromColor(raw.color());
  const Image<float> z = depthFromInput(raw.depthInput(), 0.1f, 10.f);
  const Image<float> I = undistortIntensity(gray.view(), map);
  const Image<float> Z = undistortDepth(z.view(), map);
  const std::ptrdiff_t s = raw.w;
  std::size_t inside = 0, blended = 0, nearest = 0;
  for (int v = 0; v < map.height; ++v)
    for (int u = 0; u < map.width; ++u) {
      const std::size_t i = static_cast<std::size_t>(v) * map.width + u;
      const std::int32_t b = map.base[i];
      if (b < 0) {
        EXPECT_TRUE(std::isnan(Z(u, v)));
        continue;
      }
      ++inside;
      const float ax = map.ax[i], ay = map.ay[i];
      const float* p = gray.data() + b;
      const float top = p[0] + ax * (p[1] - p[0]);
      const float bot = p[s] + ax * (p[s + 1] - p[s]);
      ASSERT_EQ(I(u, v), top + ay * (bot - top)) << u << " " << v;
      const float* q = z.data() + b;
      const float a = q[0], bb = q[1], c = q[s], d = q[s + 1];
      const bool all_valid = !std::isnan(a) && !std::isnan(bb) && !std::isnan(c) && !std::isnan(d);
      float expect;
      if (all_valid && std::max(std::max(a, bb), std::max(c, d)) - std::min(std::min(a, bb), std::min(c, d)) <=
                           0.02f * std::min(std::min(a, bb), std::min(c, d))) {
        const float zt = a + ax * (bb - a), zb = c + ax * (d - c);
        expect = zt + ay * (zb - zt);
        ++blended;
      } else {
        expect = q[(ay >= 0.5f ? s : 0) + (ax >= 0.5f ? 1 : 0)];
        ++nearest;
      }
      if (std::isnan(expect))
        ASSERT_TRUE(std::isnan(Z(u, v))) << u << " " << v;
      else
        ASSERT_EQ(Z(u, v), expect) << u << " " << v;
    }
  // Both depth rules and the outside case occur.
  EXPECT_GT(inside, map.base.size() / 2);
  EXPECT_LT(inside, map.base.size());
  EXPECT_GT(blended, 1000u);
  EXPECT_GT(nearest, 100u);
}

// Depth downsampling (vector path for 8 outputs at a time) against its rule written out: the
// mean of the valid samples within 3 % of the nearest, NaN when none is valid.
TEST(Pyramid, DepthDownsamplingFollowsItsRuleEverywhere) {
  const RawFrame raw;
  const Image<float> z = depthFromInput(raw.depthInput(), 0.1f, 10.f);
  const Image<float> d = downsampleDepth(z.view());
  ASSERT_EQ(d.width(), raw.w / 2);
  std::size_t missing = 0, mixed = 0;
  for (int y = 0; y < d.height(); ++y)
    for (int x = 0; x < d.width(); ++x) {
      const float s[4] = {z(2 * x, 2 * y), z(2 * x + 1, 2 * y), z(2 * x, 2 * y + 1), z(2 * x + 1, 2 * y + 1)};
      float zmin = std::numeric_limits<float>::infinity();
      for (float v : s)
        if (!std::isnan(v)) zmin = std::min(zmin, v);
      float sum = 0.f;
      int n = 0;
      for (float v : s)
        if (!std::isnan(v) && v <= 1.03f * zmin) {
          sum += v;
          ++n;
        }
      if (n == 0) {
        ++missing;
        ASSERT_TRUE(std::isnan(d(x, y))) << x << " " << y;
      } else {
        mixed += (n < 4) ? 1 : 0;
        ASSERT_EQ(d(x, y), sum / static_cast<float>(n)) << x << " " << y;
      }
    }
  EXPECT_GT(missing, 10u);
  EXPECT_GT(mixed, 100u);
}

// A frame that is never used at full resolution builds level 1 straight from the raw images;
// it must agree with the level 1 of the full-resolution path up to resampling differences.
TEST(Frame, HalfResolutionFrameWithoutDistortionIsTheFullPathsLevel1BitForBit) {
  // Nothing to undistort: level 1 comes from the input in one pass, with exactly the values of
  // converting level 0 and downsampling it (odd sizes included); level 0 is never built.
  for (int odd = 0; odd < 2; ++odd) {
    RawFrame raw;
    ColorInput ci = raw.color();
    DepthInput di = raw.depthInput();
    ci.width = di.width = raw.w - odd;
    ci.height = di.height = raw.h - odd;
    const PinholeCamera cam = test::testCamera(ci.width, ci.height);
    ASSERT_FALSE(cam.hasDistortion());
    for (int threads : {1, 2}) {
      FrameOptions full_opt, half_opt;
      full_opt.threads = half_opt.threads = threads;
      half_opt.finest_level = 1;
      const RgbdFrame full(cam, ci, di, full_opt);
      const RgbdFrame half(cam, ci, di, half_opt);
      EXPECT_THROW(half.intensity(0), std::invalid_argument);
      for (int l = 1; l <= 3; ++l) {
        const Image<float>&Ia = full.intensity(l), &Ib = half.intensity(l);
        const Image<float>&Za = full.depth(l), &Zb = half.depth(l);
        ASSERT_EQ(Ib.width(), Ia.width());
        ASSERT_EQ(Ib.height(), Ia.height());
        EXPECT_EQ(std::memcmp(Ia.data(), Ib.data(), Ia.size() * sizeof(float)), 0) << "level " << l;
        EXPECT_EQ(std::memcmp(Za.data(), Zb.data(), Za.size() * sizeof(float)), 0) << "level " << l;
      }
      std::size_t valid = 0;
      for (std::size_t i = 0; i < full.depth(1).size(); ++i) valid += std::isnan(full.depth(1).data()[i]) ? 0 : 1;
      EXPECT_FLOAT_EQ(half.validDepthRatio(), static_cast<float>(valid) / static_cast<float>(full.depth(1).size()));
    }
  }
  // Float input with a non-finite value: the same error as the full path.
  const int w = 64, h = 48;
  std::vector<float> gray(static_cast<std::size_t>(w * h), 0.5f);
  std::vector<float> z(static_cast<std::size_t>(w * h), 2.f);
  gray[static_cast<std::size_t>(30 * w + 17)] = std::numeric_limits<float>::infinity();
  ColorInput ci;
  ci.data = reinterpret_cast<const std::uint8_t*>(gray.data());
  ci.width = w;
  ci.height = h;
  ci.channels = 1;
  ci.type = ColorInput::Type::Float32;
  ci.row_stride = static_cast<std::ptrdiff_t>(w * sizeof(float));
  ci.pixel_stride = sizeof(float);
  DepthInput di;
  di.data = z.data();
  di.width = w;
  di.height = h;
  di.type = DepthInput::Type::Float32;
  di.row_stride = static_cast<std::ptrdiff_t>(w * sizeof(float));
  di.pixel_stride = sizeof(float);
  di.scale = 1.0;
  const PinholeCamera cam = test::testCamera(w, h);
  FrameOptions half_opt;
  half_opt.finest_level = 1;
  std::string full_error, half_error;
  try {
    RgbdFrame(cam, ci, di, FrameOptions{});
  } catch (const std::invalid_argument& e) {
    full_error = e.what();
  }
  try {
    RgbdFrame(cam, ci, di, half_opt);
  } catch (const std::invalid_argument& e) {
    half_error = e.what();
  }
  EXPECT_FALSE(full_error.empty());
  EXPECT_EQ(half_error, full_error);
}

TEST(Frame, HalfResolutionFrameMatchesTheFullPathAtLevel1) {
  const RawFrame raw;
  const PinholeCamera cam = distortedCamera(raw.w, raw.h);
  ASSERT_TRUE(cam.halfResolutionMap() != nullptr);
  FrameOptions full_opt, half_opt;
  half_opt.finest_level = 1;
  const RgbdFrame full(cam, raw.color(), raw.depthInput(), full_opt);
  const RgbdFrame half(cam, raw.color(), raw.depthInput(), half_opt);
  EXPECT_THROW(half.intensity(0), std::invalid_argument);
  EXPECT_THROW(half.referencePoints(0, {0.02f, false}), std::invalid_argument);
  const Image<float>& Ia = full.intensity(1);
  const Image<float>& Ib = half.intensity(1);
  const Image<float>& Za = full.depth(1);
  const Image<float>& Zb = half.depth(1);
  ASSERT_EQ(Ib.width(), raw.w / 2);
  ASSERT_EQ(Ib.height(), raw.h / 2);
  double sum_di = 0;
  std::size_t both = 0, far_apart = 0, only_one = 0;
  for (int y = 2; y < Ia.height() - 2; ++y)
    for (int x = 2; x < Ia.width() - 2; ++x) {
      sum_di += std::abs(Ia(x, y) - Ib(x, y));
      const bool va = !std::isnan(Za(x, y)), vb = !std::isnan(Zb(x, y));
      if (va && vb) {
        ++both;
        far_apart += std::abs(Za(x, y) - Zb(x, y)) > 0.05f * Za(x, y) ? 1 : 0;  // edges only
      } else if (va != vb) {
        ++only_one;
      }
    }
  const std::size_t n = static_cast<std::size_t>(Ia.width() - 4) * static_cast<std::size_t>(Ia.height() - 4);
  EXPECT_LT(sum_di / static_cast<double>(n), 0.01);  // intensities in [0, 1]
  EXPECT_GT(both, n / 2);
  EXPECT_LT(far_apart, both / 50);
  EXPECT_LT(only_one, n / 20);
  EXPECT_NEAR(half.validDepthRatio(), full.validDepthRatio(), 0.05);
  // Coarser levels come from level 1 as usual, and the option is validated.
  EXPECT_EQ(half.intensity(2).width(), raw.w / 4);
  FrameOptions bad;
  bad.finest_level = -1;
  EXPECT_THROW(RgbdFrame(cam, raw.color(), raw.depthInput(), bad), std::invalid_argument);
  bad.finest_level = 20;
  EXPECT_THROW(RgbdFrame(cam, raw.color(), raw.depthInput(), bad), std::invalid_argument);
}
