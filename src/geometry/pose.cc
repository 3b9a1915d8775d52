#include "geometry/pose.h"

#include <torch/torch.h>

#include <cmath>

#include "core/error.h"
#include "core/file_util.h"

namespace rayfusion {

bool Pose::IsValidMatrix(const std::vector<double>& v, double tolerance, std::string* why) {
  auto fail = [&](const std::string& reason) {
    if (why) *why = reason;
    return false;
  };
  if (v.size() != 12 && v.size() != 16) return fail(StrCat("a pose needs 12 (3x4) or 16 (4x4) numbers, found ", v.size()));
  for (double x : v)
    if (!std::isfinite(x)) return fail("pose contains NaN or infinity");
  if (v.size() == 16) {
    if (std::abs(v[12]) > tolerance || std::abs(v[13]) > tolerance || std::abs(v[14]) > tolerance ||
        std::abs(v[15] - 1.0) > tolerance)
      return fail("last row of a 4x4 pose must be 0 0 0 1");
  }
  const cv::Matx33d R(v[0], v[1], v[2], v[4], v[5], v[6], v[8], v[9], v[10]);
  const cv::Matx33d should_be_identity = R.t() * R;
  double err = 0.0;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) err = std::max(err, std::abs(should_be_identity(i, j) - (i == j ? 1.0 : 0.0)));
  if (err > tolerance) return fail(StrCat("rotation is not orthonormal (max |R^T R - I| = ", err, "); is it scaled or sheared?"));
  if (cv::determinant(R) < 0) return fail("rotation has determinant -1 (a reflection, not a rigid motion)");
  return true;
}

Pose Pose::FromNumbers(const std::vector<double>& v, const std::string& source, double tolerance) {
  std::string why;
  RAYFUSION_CHECK(IsValidMatrix(v, tolerance, &why), source, ": invalid pose: ", why);
  cv::Matx33d R(v[0], v[1], v[2], v[4], v[5], v[6], v[8], v[9], v[10]);
  // Re-orthonormalise (SVD) so that accumulated text rounding does not drift through compositions.
  cv::SVD svd(R);
  R = cv::Matx33d(cv::Mat(svd.u * svd.vt));
  return Pose(R, cv::Vec3d(v[3], v[7], v[11]));
}

Pose Pose::FromMatrix(const cv::Matx44d& M, const std::string& source, double tolerance) {
  return FromNumbers(std::vector<double>(M.val, M.val + 16), source, tolerance);
}

Pose Pose::FromQuaternion(double qx, double qy, double qz, double qw, const cv::Vec3d& t, const std::string& source) {
  const double n = std::sqrt(qx * qx + qy * qy + qz * qz + qw * qw);
  RAYFUSION_CHECK(std::isfinite(n) && n > 1e-12, source, ": quaternion is zero or not finite");
  for (int i = 0; i < 3; ++i) RAYFUSION_CHECK(std::isfinite(t[i]), source, ": translation is not finite");
  qx /= n;
  qy /= n;
  qz /= n;
  qw /= n;
  const cv::Matx33d R(1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw),
                      2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw),
                      2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy));
  return Pose(R, t);
}

Pose Pose::FromFile(const std::string& path) { return FromNumbers(ReadNumbers(path), path); }

Pose Pose::MirroredX() const {
  const cv::Matx33d M(-1, 0, 0, 0, 1, 0, 0, 0, 1);
  return Pose(M * R_ * M, M * t_);
}

double Pose::RotationAngleRad() const {
  const double c = std::clamp((cv::trace(R_) - 1.0) / 2.0, -1.0, 1.0);
  return std::acos(c);
}

cv::Matx44d Pose::Matrix() const {
  return {R_(0, 0), R_(0, 1), R_(0, 2), t_[0], R_(1, 0), R_(1, 1), R_(1, 2), t_[1],
          R_(2, 0), R_(2, 1), R_(2, 2), t_[2], 0, 0, 0, 1};
}

torch::Tensor Pose::ToTensor() const {
  const cv::Matx44d M = Matrix();
  return torch::from_blob(const_cast<double*>(M.val), {4, 4}, torch::kFloat64).to(torch::kFloat32);
}

std::string Pose::ToString() const {
  return StrCat("t=[", t_[0], ", ", t_[1], ", ", t_[2], "] angle=", RotationAngleRad() * 180.0 / M_PI, "deg");
}

}  // namespace rayfusion
