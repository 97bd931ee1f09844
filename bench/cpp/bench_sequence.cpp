// Frame-to-frame tracking of raw 640x480 frames (NN.rgb: uint8 RGB, NN.depth: uint16 /5000),
// as written by bench/cpp/export_raw.py, with the camera of DIR/camera.txt (written by it too):
// median time per frame of frame preparation and alignment, iterations and points. Usage:
//   bench_sequence DIR [frames] [threads] [finest_level] [min_gradient] [selection]
#include "raw_frames.hpp"
#include "timing.hpp"
#include "densevo/optim/align.hpp"

#include "../../cpp/tests/test_scene.hpp"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <memory>
#include <string>
#include <vector>

using namespace densevo;
using densevo::bench::Clock;
using densevo::bench::median;
using densevo::bench::ms;
using densevo::bench::readCamera;
using densevo::bench::readRaw;

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: %s DIR [frames] [threads] [finest_level] [min_gradient] [selection]\n", argv[0]);
    return 2;
  }
  const std::string dir = argv[1];
  const int frames = argc > 2 ? std::atoi(argv[2]) : 10;
  AlignOptions opt;
  opt.threads = argc > 3 ? std::atoi(argv[3]) : 1;
  opt.finest_level = argc > 4 ? std::atoi(argv[4]) : 0;
  if (argc > 5) opt.min_gradient = static_cast<float>(std::atof(argv[5]));
  if (argc > 6) opt.selection = densevo::parseSelectionRule(argv[6]);  // "threshold" or "adaptive"
  const PinholeCamera cam = readCamera(dir);
  const int W = cam.width(), H = cam.height();
  std::vector<std::vector<std::uint8_t>> rgb;
  std::vector<std::vector<std::uint16_t>> depth;
  for (int i = 0; i < frames; ++i) {
    char name[64];
    std::snprintf(name, sizeof(name), "/%02d", i);
    rgb.push_back(readRaw<std::uint8_t>(dir + name + ".rgb", static_cast<std::size_t>(W) * H * 3));
    depth.push_back(readRaw<std::uint16_t>(dir + name + ".depth", static_cast<std::size_t>(W) * H));
  }
  std::vector<double> t_prep, t_align, t_total;
  std::unique_ptr<RgbdFrame> prev;
  SE3d motion;
  long iterations = 0, points = 0;
  for (int rep = 0; rep < 3; ++rep) {
    prev.reset();
    for (int i = 0; i < frames; ++i) {
      const ColorInput ci = test::packedColor(rgb[i].data(), W, H, 3);
      const DepthInput di = test::packedDepth(depth[i].data(), W, H);
      auto a = Clock::now();
      FrameOptions fo;
      fo.threads = opt.threads;  // frame preparation on as many threads as the alignment
      fo.finest_level = opt.finest_level;  // levels below the finest one used are not built
      auto cur = std::make_unique<RgbdFrame>(cam, ci, di, fo);
      // Preparation as a tracker needs it: the current frame's gradients on every level used
      // (its reference points are built when it becomes the reference, inside align).
      for (int l = opt.finest_level; l < opt.levels; ++l) cur->intensityGradient(l);
      auto b = Clock::now();
      if (prev) {
        const AlignResult r = align(*prev, *cur, opt, motion);
        motion = r.T_cur_ref;
        iterations += r.iterations;
        points += static_cast<long>(r.levels.back().points);
      }
      auto c = Clock::now();
      if (prev) {
        t_prep.push_back(ms(a, b));
        t_align.push_back(ms(b, c));
        t_total.push_back(ms(a, c));
      }
      prev = std::move(cur);
    }
  }
  const double n = static_cast<double>(t_align.size());
  std::printf("threads %d finest_level %d min_gradient %.4f: median ms/frame prepare %.2f align %.2f total %.2f; "
              "iterations %.1f, finest points %.0f\n",
              opt.threads, opt.finest_level, opt.min_gradient, median(t_prep), median(t_align), median(t_total),
              iterations / n, points / n);
  return 0;
}
