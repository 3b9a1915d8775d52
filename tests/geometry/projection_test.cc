#include "geometry/projection.h"

#include <gtest/gtest.h>

#include <cmath>

namespace rayfusion {
namespace {

const Intrinsics kK{525.0, 520.0, 319.5, 239.5};

TEST(Projection, BackProjectThenProjectReturnsThePixel) {
  for (double u : {0.0, 100.25, 639.0})
    for (double v : {0.0, 240.75, 479.0})
      for (double d : {0.01, 1.5, 80.0}) {
        const cv::Vec3d X = BackProject(kK, u, v, d);
        EXPECT_DOUBLE_EQ(X[2], d);
        double u2, v2;
        ASSERT_TRUE(Project(kK, X, &u2, &v2));
        EXPECT_NEAR(u2, u, 1e-6);
        EXPECT_NEAR(v2, v, 1e-6);
      }
}

TEST(Projection, BehindTheCameraIsRejected) {
  double u = -1, v = -1;
  EXPECT_FALSE(Project(kK, {0.1, 0.1, -1.0}, &u, &v));
  EXPECT_FALSE(Project(kK, {0.1, 0.1, 0.0}, &u, &v));
  EXPECT_EQ(u, -1);
}

TEST(Projection, KnownValue) {
  double u, v;
  ASSERT_TRUE(Project(kK, {1.0, -0.5, 2.0}, &u, &v));
  EXPECT_NEAR(u, 525.0 * 0.5 + 319.5, 1e-12);
  EXPECT_NEAR(v, 520.0 * -0.25 + 239.5, 1e-12);
}

TEST(Projection, ReprojectingAPlaneBetweenTwoPosesAgrees) {
  // A fronto-parallel wall at z = 3 m seen from two cameras 0.2 m apart along x.
  const int W = 64, H = 48;
  const Intrinsics K{50, 50, 31.5, 23.5};
  cv::Mat wall(H, W, CV_32F, cv::Scalar(3.0f));
  const Pose T0 = Pose::Identity();
  const Pose T1(cv::Matx33d::eye(), {0.2, 0, 0});
  const auto stats = ReprojectDepth(wall, K, T0, wall, K, T1, 1);
  EXPECT_GT(stats.num_compared, W * H / 2);
  EXPECT_LT(stats.median_relative_error, 1e-6);
  // A wrong pose (moved in depth) shows up as error.
  const Pose T2(cv::Matx33d::eye(), {0, 0, 0.3});
  EXPECT_NEAR(ReprojectDepth(wall, K, T0, wall, K, T2, 1).median_relative_error, 0.3 / 3.0, 1e-6);
}

}  // namespace
}  // namespace rayfusion
