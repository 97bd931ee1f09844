// The depth check of the odometry (depth_check.hpp): a correct motion agrees, a wrong one does
// not, nothing in view gives NaN, and bad arguments throw. python/tests/test_depth_check.py
// compares the count with a numpy evaluation of the rule.
#include "densevo/odometry/depth_check.hpp"

#include "test_scene.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <stdexcept>

using namespace densevo;

TEST(DepthCheck, SeparatesTheTrueMotionFromAWrongOne) {
  const test::FramePair p;
  for (int level : {0, 2}) {
    const DepthAgreement good = depthAgreement(*p.ref, *p.cur, p.T_cur_ref.matrix(), level, 0.03, 0.01);
    EXPECT_GT(good.compared, 1000u >> (2 * level));
    EXPECT_GT(good.share, 0.95) << "level " << level;
    Eigen::Matrix<double, 6, 1> turn;
    turn << 0, 0, 0, 0, 0.14, 0;  // 8 deg about y
    const DepthAgreement bad =
        depthAgreement(*p.ref, *p.cur, (SE3d::exp(turn) * p.T_cur_ref).matrix(), level, 0.03, 0.01);
    EXPECT_LT(bad.share, 0.8) << "level " << level;
  }
}

TEST(DepthCheck, NothingComparedGivesNaN) {
  const test::FramePair p;
  Eigen::Matrix4d behind = Eigen::Matrix4d::Identity();
  behind(2, 3) = -100.0;
  const DepthAgreement d = depthAgreement(*p.ref, *p.cur, behind, 1, 0.03, 0.01);
  EXPECT_EQ(d.compared, 0u);
  EXPECT_TRUE(std::isnan(d.share));
}

TEST(DepthCheck, BadArgumentsThrow) {
  const test::FramePair p;
  const Eigen::Matrix4d I = Eigen::Matrix4d::Identity();
  EXPECT_THROW(depthAgreement(*p.ref, *p.cur, I, -1, 0.03, 0.01), std::invalid_argument);
  EXPECT_THROW(depthAgreement(*p.ref, *p.cur, I, p.ref->maxLevels(), 0.03, 0.01), std::invalid_argument);
  const PinholeCamera small = test::testCamera(160, 120);
  const auto other = test::renderFrame(p.scene, small, SE3d());
  EXPECT_THROW(depthAgreement(*p.ref, *other, I, 0, 0.03, 0.01), std::invalid_argument);
}
