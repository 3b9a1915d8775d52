#include "geometry/pose.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>

#include "core/error.h"

namespace rayfusion {
namespace {

Pose RotZ(double angle_rad, const cv::Vec3d& t) {
  const double c = std::cos(angle_rad), s = std::sin(angle_rad);
  return Pose(cv::Matx33d(c, -s, 0, s, c, 0, 0, 0, 1), t);
}

void ExpectNear(const cv::Vec3d& a, const cv::Vec3d& b, double tol) {
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(a[i], b[i], tol) << "component " << i;
}

TEST(Pose, ComposeAndInverse) {
  const Pose A = RotZ(0.3, {1, 2, 3});
  const Pose B = RotZ(-1.1, {-0.5, 0.25, 4});
  const cv::Vec3d p(0.7, -0.1, 2.5);
  ExpectNear((A * B).Transform(p), A.Transform(B.Transform(p)), 1e-12);
  ExpectNear((A * A.Inverse()).Transform(p), p, 1e-12);
  ExpectNear(A.Inverse().Transform(A.Transform(p)), p, 1e-12);
}

TEST(Pose, RelativePoseOfAKnownMotion) {
  // Camera 0 at the origin; camera 1 moved 0.5 m along world x and turned 90 degrees about z.
  const Pose T0 = Pose::Identity();
  const Pose T1 = RotZ(M_PI / 2, {0.5, 0, 0});
  const Pose rel = RelativePose(T0, T1);  // current (1) camera frame -> previous (0) camera frame
  // The origin of camera 1 is at (0.5, 0, 0) in camera 0.
  ExpectNear(rel.Transform({0, 0, 0}), {0.5, 0, 0}, 1e-12);
  // Camera 1's x axis points along camera 0's y axis.
  ExpectNear(rel.Transform({1, 0, 0}), {0.5, 1, 0}, 1e-12);
  EXPECT_NEAR(rel.RotationAngleRad(), M_PI / 2, 1e-12);
  EXPECT_NEAR(rel.TranslationNorm(), 0.5, 1e-12);
}

TEST(Pose, ValidationRejectsNaNNonRigidAndReflections) {
  std::vector<double> good = {1, 0, 0, 1, 0, 1, 0, 2, 0, 0, 1, 3, 0, 0, 0, 1};
  EXPECT_NO_THROW(Pose::FromNumbers(good, "t"));
  auto nan = good;
  nan[5] = NAN;
  auto inf = good;
  inf[0] = -INFINITY;
  auto scaled = good;
  scaled[0] = scaled[5] = scaled[10] = 2.0;
  auto reflect = good;
  reflect[0] = -1.0;
  auto last_row = good;
  last_row[15] = 0.0;
  for (const auto& bad : {nan, inf, scaled, reflect, last_row}) {
    EXPECT_FALSE(Pose::IsValidMatrix(bad));
    try {
      Pose::FromNumbers(bad, "pose/7.txt");
      ADD_FAILURE() << "accepted an invalid pose";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("pose/7.txt"), std::string::npos);
    }
  }
  EXPECT_THROW(Pose::FromNumbers({1, 2, 3}, "t"), Error);
  // A 3x4 is accepted.
  EXPECT_NO_THROW(Pose::FromNumbers({1, 0, 0, 1, 0, 1, 0, 2, 0, 0, 1, 3}, "t"));
}

TEST(Pose, QuaternionMatchesRotation) {
  const double a = 0.4;
  const Pose q = Pose::FromQuaternion(0, 0, std::sin(a / 2), std::cos(a / 2), {1, 2, 3}, "t");
  const Pose r = RotZ(a, {1, 2, 3});
  ExpectNear(q.Transform({0.3, 0.2, 0.1}), r.Transform({0.3, 0.2, 0.1}), 1e-12);
  // Unnormalised quaternions are normalised.
  const Pose q2 = Pose::FromQuaternion(0, 0, 2 * std::sin(a / 2), 2 * std::cos(a / 2), {1, 2, 3}, "t");
  ExpectNear(q2.Transform({0.3, 0.2, 0.1}), r.Transform({0.3, 0.2, 0.1}), 1e-12);
  EXPECT_THROW(Pose::FromQuaternion(0, 0, 0, 0, {0, 0, 0}, "t"), Error);
}

TEST(Pose, MirrorConjugationIsRigidAndCommutesWithComposition) {
  const Pose A = RotZ(0.3, {1, 2, 3}) * Pose(cv::Matx33d(1, 0, 0, 0, std::cos(0.2), -std::sin(0.2), 0, std::sin(0.2), std::cos(0.2)), {0, 0, 0});
  const Pose B = RotZ(-0.7, {0.1, 0, -1});
  EXPECT_NEAR(cv::determinant(A.MirroredX().R()), 1.0, 1e-12);
  const cv::Vec3d p(0.2, 0.3, 1.5);
  ExpectNear((A * B).MirroredX().Transform(p), A.MirroredX().Transform(B.MirroredX().Transform(p)), 1e-12);
  // Mirroring the point and mirroring the transform agree.
  const cv::Vec3d mp(-p[0], p[1], p[2]);
  const cv::Vec3d Ap = A.Transform(p);
  ExpectNear(A.MirroredX().Transform(mp), {-Ap[0], Ap[1], Ap[2]}, 1e-12);
}

TEST(Pose, TensorLayout) {
  const auto t = RotZ(0.0, {1, 2, 3}).ToTensor();
  EXPECT_EQ(t.sizes(), (std::vector<int64_t>{4, 4}));
  EXPECT_FLOAT_EQ(t[1][3].item<float>(), 2.0f);
  EXPECT_FLOAT_EQ(t[3][3].item<float>(), 1.0f);
}

}  // namespace
}  // namespace rayfusion
