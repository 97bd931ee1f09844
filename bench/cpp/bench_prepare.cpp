// The passes of frame preparation one at a time, on the first raw frame of DIR (written by
// bench/cpp/export_raw.py, with DIR/camera.txt), with both kernel sets alternating: for each
// pass and set the fastest of `rounds` calls in microseconds (the minimum, because on a shared
// machine every other statistic measures the other processes as well). Usage:
//   bench_prepare DIR [rounds]
#include "raw_frames.hpp"
#include "densevo/camera/pinhole.hpp"
#include "densevo/image/pyramid.hpp"
#include "densevo/simd/dispatch.hpp"

#include "../../cpp/tests/test_scene.hpp"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <string>
#include <vector>

using namespace densevo;
using densevo::bench::readCamera;
using densevo::bench::readRaw;
using Clock = std::chrono::steady_clock;

namespace {
template <class F>
double microseconds(F&& f) {
  const auto a = Clock::now();
  f();
  return std::chrono::duration<double, std::micro>(Clock::now() - a).count();
}
}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: %s DIR [rounds]\n", argv[0]);
    return 2;
  }
  const std::string dir = argv[1];
  const int rounds = argc > 2 ? std::max(1, std::atoi(argv[2])) : 200;
  const PinholeCamera cam = readCamera(dir);
  const int W = cam.width(), H = cam.height();
  const auto rgb = readRaw<std::uint8_t>(dir + "/00.rgb", static_cast<std::size_t>(W) * H * 3);
  const auto raw_depth = readRaw<std::uint16_t>(dir + "/00.depth", static_cast<std::size_t>(W) * H);
  const ColorInput ci = test::packedColor(rgb.data(), W, H, 3);
  const DepthInput di = test::packedDepth(raw_depth.data(), W, H);
  const float zmin = 0.f, zmax = 100.f;

  std::vector<simd::KernelSet> sets{simd::KernelSet::kGeneric};
  if (simd::avx2Usable()) sets.push_back(simd::KernelSet::kAvx2Fma);
  const char* names[] = {"gray from RGB", "depth from uint16", "undistortFrame (level 0)",
                         "undistortToHalf (level 1)", "gradient texels (level 0)", "2x2 intensity means",
                         "2x2 depth rule"};
  constexpr int kPasses = 7;
  std::vector<std::vector<double>> best(sets.size(), std::vector<double>(kPasses, 1e300));
  Image<float> gray = intensityFromColor(ci, 1), z = depthFromInput(di, zmin, zmax, 1), i0, z0, i1, z1, out;
  Image<Texel4> texels;
  for (int r = 0; r < rounds; ++r) {
    for (std::size_t s = 0; s < sets.size(); ++s) {
      simd::setKernels(sets[s]);
      double t[kPasses];
      t[0] = microseconds([&] { gray = intensityFromColor(ci, 1); });
      t[1] = microseconds([&] { z = depthFromInput(di, zmin, zmax, 1); });
      t[2] = cam.undistortMap() ? microseconds([&] { undistortFrame(gray.view(), di, *cam.undistortMap(), zmin, zmax, i0, z0, 1); })
                                : 0.0;
      t[3] = cam.halfResolutionMap()
                 ? microseconds([&] { undistortToHalf(gray.view(), z.view(), *cam.halfResolutionMap(), i1, z1, 1); })
                 : 0.0;
      const Image<float>& level0 = cam.undistortMap() ? i0 : gray;
      const Image<float>& depth0 = cam.undistortMap() ? z0 : z;
      t[4] = microseconds([&] { texels = valueAndGradient(level0.view(), 1); });
      t[5] = microseconds([&] { out = downsampleIntensity(level0.view(), 1); });
      t[6] = microseconds([&] { out = downsampleDepth(depth0.view(), 1); });
      for (int k = 0; k < kPasses; ++k) best[s][k] = std::min(best[s][k], t[k]);
    }
  }
  simd::setKernels("auto");
  std::printf("%dx%d frame 00 of %s, fastest of %d rounds, 1 thread, microseconds\n", W, H, dir.c_str(), rounds);
  std::printf("%-28s", "pass");
  for (simd::KernelSet s : sets) std::printf("%12s", simd::kernelSetName(s));
  std::printf("\n");
  for (int k = 0; k < kPasses; ++k) {
    if ((k == 2 && !cam.undistortMap()) || (k == 3 && !cam.halfResolutionMap())) continue;
    std::printf("%-28s", names[k]);
    for (std::size_t s = 0; s < sets.size(); ++s) std::printf("%12.0f", best[s][k]);
    std::printf("\n");
  }
  return 0;
}
