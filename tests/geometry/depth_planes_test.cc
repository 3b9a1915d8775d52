#include "geometry/depth_planes.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "config/config_tree.h"
#include "core/config.h"
#include "core/error.h"

namespace rayfusion {
namespace {

TEST(DepthPlanes, UniformSpacingAndEnds) {
  const DepthPlanes p(0.001, 10.0, 16);
  EXPECT_DOUBLE_EQ(p.Depth(0), 0.001);
  EXPECT_NEAR(p.Depth(15), 10.0, 1e-12);
  EXPECT_NEAR(p.step_m(), 9.999 / 15.0, 1e-15);
  const auto t = p.DepthsTensor(torch::kFloat32);
  EXPECT_EQ(t.size(0), 16);
  EXPECT_NEAR(t[7].item<float>(), p.Depth(7), 1e-6);
}

TEST(DepthPlanes, NearestAndInterpolation) {
  const DepthPlanes p(1.0, 4.0, 4);  // planes at 1, 2, 3, 4 m
  EXPECT_EQ(p.Nearest(2.4), 1);
  EXPECT_EQ(p.Nearest(2.6), 2);
  EXPECT_EQ(p.Nearest(0.1), 0);
  EXPECT_EQ(p.Nearest(99.0), 3);
  auto on = p.Interpolate(3.0);  // exactly on plane 2
  EXPECT_EQ(on.lower, 2);
  EXPECT_DOUBLE_EQ(on.weight_lower, 1.0);
  EXPECT_DOUBLE_EQ(on.weight_upper, 0.0);
  auto between = p.Interpolate(2.25);
  EXPECT_EQ(between.lower, 1);
  EXPECT_EQ(between.upper, 2);
  EXPECT_DOUBLE_EQ(between.weight_lower, 0.75);
  EXPECT_DOUBLE_EQ(between.weight_upper, 0.25);
  auto above = p.Interpolate(9.0);  // clamped to d_max = plane 3
  EXPECT_EQ(above.lower, 3);
  EXPECT_DOUBLE_EQ(above.weight_lower, 1.0);
  auto below = p.Interpolate(0.0);
  EXPECT_EQ(below.lower, 0);
  EXPECT_DOUBLE_EQ(below.weight_lower, 1.0);
}

TEST(DepthPlanes, InvalidRangesAreErrors) {
  EXPECT_THROW(DepthPlanes(5.0, 1.0, 16), Error);
  EXPECT_THROW(DepthPlanes(0.0, 1.0, 1), Error);
  EXPECT_THROW(DepthPlanes(-1.0, 1.0, 16), Error);
}

TEST(DepthPlanes, FromConfig) {
  const Config cfg = LoadConfig("", {"model.num_planes=32", "model.depth_max_m=6"});
  const DepthPlanes p = DepthPlanes::FromConfig(cfg);
  EXPECT_EQ(p.size(), 32);
  EXPECT_NEAR(p.Depth(31), 6.0, 1e-12);
}

}  // namespace
}  // namespace rayfusion
