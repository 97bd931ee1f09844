// Micro-benchmarks of the hot parts of the core on a ray-cast 640x480 pair: frame
// preparation (conversion + pyramid + gradients + reference points), linearisation of one
// level, one whole alignment. Prints medians over repetitions; run from bench/run_micro.sh
// or directly: bench_core [repetitions] [threads] [threshold|adaptive].
#include "densevo/optim/align.hpp"

#include "timing.hpp"
#include "../../cpp/tests/test_scene.hpp"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <vector>

using namespace densevo;
using densevo::bench::Clock;
using densevo::bench::median;
using densevo::bench::ms;

int main(int argc, char** argv) {
  const int reps = argc > 1 ? std::atoi(argv[1]) : 30;
  const int threads = argc > 2 ? std::atoi(argv[2]) : 1;
  const PinholeCamera cam = test::testCamera(640, 480);
  test::BoxScene scene;
  Eigen::Matrix<double, 6, 1> xi;
  xi << 0.01, -0.005, 0.012, 0.004, -0.006, 0.003;
  const SE3d T_cur_ref = SE3d::exp(xi);
  Image<float> I0, Z0, I1, Z1;
  scene.render(cam, SE3d(), I0, Z0, 2);
  scene.render(cam, T_cur_ref.inverse(), I1, Z1, 2);

  AlignOptions opt;
  opt.threads = threads;
  if (argc > 3) opt.selection = parseSelectionRule(argv[3]);
  std::vector<double> t_frame, t_prepare, t_lin0, t_lin1, t_align, t_align_nocov;
  int iterations = 0;
  for (int r = 0; r < reps; ++r) {
    auto a = Clock::now();
    auto ref = test::makeFrame(cam, I0, Z0);
    auto cur = test::makeFrame(cam, I1, Z1);
    auto b = Clock::now();
    for (int l = 0; l < opt.levels; ++l) {
      ref->referencePoints(l, opt.selectionAt(l, false));
      cur->intensityGradient(l);
    }
    auto c = Clock::now();
    t_frame.push_back(ms(a, b) / 2);
    t_prepare.push_back(ms(b, c) / 2);
    Aligner al(*ref, *cur, opt);
    auto d = Clock::now();
    al.linearize(0, T_cur_ref);
    auto e = Clock::now();
    al.linearize(1, T_cur_ref);
    auto f = Clock::now();
    t_lin0.push_back(ms(d, e));
    t_lin1.push_back(ms(e, f));
    auto g = Clock::now();
    const AlignResult res = align(*ref, *cur, opt);
    auto h = Clock::now();
    t_align.push_back(ms(g, h));
    iterations = res.iterations;
    AlignOptions o2 = opt;
    o2.covariance_window = 0;
    auto i = Clock::now();
    align(*ref, *cur, o2);
    auto j = Clock::now();
    t_align_nocov.push_back(ms(i, j));
  }
  std::printf("threads %d, %d repetitions, selection %s, medians in ms\n", threads, reps, toString(opt.selection));
  std::printf("frame construction (convert)       %8.3f\n", median(t_frame));
  std::printf("frame preparation (pyramid+grad+ref)%7.3f\n", median(t_prepare));
  std::printf("linearize level 0                  %8.3f\n", median(t_lin0));
  std::printf("linearize level 1                  %8.3f\n", median(t_lin1));
  std::printf("align (prepared frames)            %8.3f  (%d iterations)\n", median(t_align), iterations);
  std::printf("align without HAC covariance       %8.3f\n", median(t_align_nocov));
  return 0;
}
