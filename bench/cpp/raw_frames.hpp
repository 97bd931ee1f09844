// Readers of the raw frames written by bench/cpp/export_raw.py, shared by the bench programs:
// DIR/NN.rgb (uint8 RGB), DIR/NN.depth (uint16, depth * 5000) and DIR/camera.txt
// ("fx fy cx cy width height [k1 k2 p1 p2 k3]"). A file that cannot be read ends the program.
// test::packedColor and test::packedDepth (cpp/tests/test_scene.hpp) view the frames as the
// core's inputs.
#pragma once

#include "densevo/camera/pinhole.hpp"

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <string>
#include <vector>

namespace densevo::bench {

template <class T>
std::vector<T> readRaw(const std::string& path, std::size_t n) {
  std::vector<T> v(n);
  std::ifstream f(path, std::ios::binary);
  if (!f.read(reinterpret_cast<char*>(v.data()), static_cast<std::streamsize>(n * sizeof(T)))) {
    std::fprintf(stderr, "cannot read %s (export the frames with bench/cpp/export_raw.py)\n", path.c_str());
    std::exit(1);
  }
  return v;
}

inline PinholeCamera readCamera(const std::string& dir) {
  std::ifstream f(dir + "/camera.txt");
  double fx, fy, cx, cy;
  int w, h;
  if (!f || !(f >> fx >> fy >> cx >> cy >> w >> h)) {
    std::fprintf(stderr, "cannot read %s/camera.txt\n", dir.c_str());
    std::exit(1);
  }
  Distortion d{0, 0, 0, 0, 0};
  double k[5];
  if (f >> k[0] >> k[1] >> k[2] >> k[3] >> k[4]) d = Distortion{k[0], k[1], k[2], k[3], k[4]};
  return PinholeCamera(fx, fy, cx, cy, w, h, d);
}

}  // namespace densevo::bench
