// Rigid transforms in SE(3), metres. A camera pose is camera-to-world: X_world = R X_cam + t.
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <vector>

namespace at {
class Tensor;
}

namespace rayfusion {

class Pose {
 public:
  Pose() : R_(cv::Matx33d::eye()), t_(0, 0, 0) {}
  Pose(const cv::Matx33d& R, const cv::Vec3d& t) : R_(R), t_(t) {}

  static Pose Identity() { return Pose(); }
  // From 12 (3x4, row-major) or 16 (4x4) numbers. Throws naming `source` on NaN/inf, a rotation that is
  // not orthonormal with det +1 (tolerance `tolerance`), or a 4x4 whose last row is not 0 0 0 1.
  static Pose FromNumbers(const std::vector<double>& values, const std::string& source, double tolerance = 1e-3);
  static Pose FromMatrix(const cv::Matx44d& M, const std::string& source, double tolerance = 1e-3);
  // Unit quaternion (normalised here; zero norm is an error) and translation, as in TUM trajectories.
  static Pose FromQuaternion(double qx, double qy, double qz, double qw, const cv::Vec3d& t,
                             const std::string& source);
  // Reads FromNumbers from a text file (ScanNet pose/<i>.txt, VOID absolute_pose/<t>.txt).
  static Pose FromFile(const std::string& path);

  // True when `values` would make a valid pose (used to skip ScanNet's -inf poses with a count).
  static bool IsValidMatrix(const std::vector<double>& values, double tolerance = 1e-3, std::string* why = nullptr);

  const cv::Matx33d& R() const { return R_; }
  const cv::Vec3d& t() const { return t_; }

  Pose operator*(const Pose& other) const { return Pose(R_ * other.R_, R_ * other.t_ + t_); }
  Pose Inverse() const {
    const cv::Matx33d Rt = R_.t();
    return Pose(Rt, -(Rt * t_));
  }
  cv::Vec3d Transform(const cv::Vec3d& p) const { return R_ * p + t_; }

  // The pose conjugated by the mirror x -> -x: M T M with M = diag(-1, 1, 1). Applied to every pose of
  // a clip whose images are flipped left-right, it keeps reprojection between the frames consistent.
  Pose MirroredX() const;

  // Rotation angle in radians and translation length in metres.
  double RotationAngleRad() const;
  double TranslationNorm() const { return cv::norm(t_); }

  cv::Matx44d Matrix() const;
  // 4x4 float32 tensor.
  at::Tensor ToTensor() const;
  std::string ToString() const;

 private:
  cv::Matx33d R_;
  cv::Vec3d t_;
};

// The transform taking points from the current camera's frame to the previous camera's frame:
// T_prev^-1 * T_cur, both camera-to-world.
inline Pose RelativePose(const Pose& prev_cam_to_world, const Pose& cur_cam_to_world) {
  return prev_cam_to_world.Inverse() * cur_cam_to_world;
}

}  // namespace rayfusion
