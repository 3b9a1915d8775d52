#include "geometry/intrinsics.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "core/error.h"
#include "geometry/projection.h"
#include "support/testing.h"

namespace rayfusion {
namespace {

const Intrinsics kK{500.0, 480.0, 319.5, 239.5};

TEST(Intrinsics, FromNumbers3x3And4x4And3x4) {
  const auto a = Intrinsics::FromNumbers({500, 0, 319.5, 0, 480, 239.5, 0, 0, 1}, "t");
  const auto b = Intrinsics::FromNumbers({500, 0, 319.5, 0, 0, 480, 239.5, 0, 0, 0, 1, 0, 0, 0, 0, 1}, "t");
  const auto c = Intrinsics::FromNumbers({500, 0, 319.5, 44.8, 0, 480, 239.5, 0.2, 0, 0, 1, 0.003}, "t");
  for (const auto& K : {a, b, c}) {
    EXPECT_DOUBLE_EQ(K.fx_px, 500);
    EXPECT_DOUBLE_EQ(K.fy_px, 480);
    EXPECT_DOUBLE_EQ(K.cx_px, 319.5);
    EXPECT_DOUBLE_EQ(K.cy_px, 239.5);
  }
  EXPECT_THROW(Intrinsics::FromNumbers({1, 2, 3}, "t"), Error);
  EXPECT_THROW(Intrinsics::FromNumbers({-5, 0, 1, 0, 5, 1, 0, 0, 1}, "t"), Error);
  EXPECT_THROW(Intrinsics::FromNumbers({NAN, 0, 1, 0, 5, 1, 0, 0, 1}, "t"), Error);
  // NaN or infinity in the numbers no field takes (the last row) is a corrupt file too, named.
  EXPECT_NE(testing::ErrorMessageOf([] { Intrinsics::FromNumbers({5, 0, 1, 0, 5, 1, 0, 0, INFINITY}, "K.txt"); })
                .find("K.txt: intrinsics contain NaN or infinity"),
            std::string::npos);
  EXPECT_THROW(Intrinsics::FromNumbers({5, 0, 1, 0, 0, 5, 1, 0, 0, 0, 1, 0, 0, 0, NAN, 1}, "t"), Error);
}

TEST(Intrinsics, ScalingIsPixelCentreAware) {
  // Halving a 640-wide image: pixel centre 319.5 (image centre) stays the centre, 159.5.
  const Intrinsics h = kK.Resized(640, 480, 320, 240);
  EXPECT_DOUBLE_EQ(h.fx_px, 250);
  EXPECT_DOUBLE_EQ(h.cx_px, 159.5);
  EXPECT_DOUBLE_EQ(h.cy_px, 119.5);
  // The 1/4 volume: cell j covers pixels 4j..4j+3, so cell 0's centre is pixel 1.5.
  const Intrinsics q = Intrinsics{100, 100, 1.5, 1.5}.Scaled(0.25, 0.25);
  EXPECT_DOUBLE_EQ(q.cx_px, 0.0);
  EXPECT_DOUBLE_EQ(q.fx_px, 25.0);
}

TEST(Intrinsics, CropAndFlipKeepProjectionConsistent) {
  const cv::Vec3d X(0.3, -0.2, 2.0);
  double u, v;
  ASSERT_TRUE(Project(kK, X, &u, &v));
  double uc, vc;
  ASSERT_TRUE(Project(kK.Cropped(10, 20), X, &uc, &vc));
  EXPECT_NEAR(uc, u - 10, 1e-9);
  EXPECT_NEAR(vc, v - 20, 1e-9);
  // Flipping the image mirrors the scene: the mirrored point lands on the mirrored pixel.
  double uf, vf;
  ASSERT_TRUE(Project(kK.FlippedHorizontally(640), cv::Vec3d(-X[0], X[1], X[2]), &uf, &vf));
  EXPECT_NEAR(uf, 639 - u, 1e-9);
  EXPECT_NEAR(vf, v, 1e-9);
}

TEST(Intrinsics, TensorAndFile) {
  const auto t = kK.ToTensor();
  EXPECT_FLOAT_EQ(t[0][2].item<float>(), 319.5f);
  EXPECT_FLOAT_EQ(t[1][1].item<float>(), 480.0f);
  testing::TempDir dir;
  testing::WriteFile(dir / "K.txt", "500 0 319.5\n0 480 239.5\n0 0 1\n");
  EXPECT_DOUBLE_EQ(Intrinsics::FromFile((dir / "K.txt").string()).fy_px, 480.0);
  try {
    Intrinsics::FromFile((dir / "nope.txt").string());
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("nope.txt"), std::string::npos);
  }
}

}  // namespace
}  // namespace rayfusion
