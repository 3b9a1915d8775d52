// Back-projection of a pixel with depth into camera coordinates, and projection back (pinhole, metres).
// Depth is the z coordinate (not the ray length), as in every dataset we read.
#pragma once

#include <opencv2/core.hpp>
#include <vector>

#include "geometry/intrinsics.h"
#include "geometry/pose.h"

namespace rayfusion {

// X_cam = depth_m * K^-1 [u v 1]^T.
inline cv::Vec3d BackProject(const Intrinsics& K, double u_px, double v_px, double depth_m) {
  return {(u_px - K.cx_px) / K.fx_px * depth_m, (v_px - K.cy_px) / K.fy_px * depth_m, depth_m};
}

// Projects a camera-frame point. Returns false (and leaves outputs untouched) when the point is not in
// front of the camera (z <= min_depth_m).
inline bool Project(const Intrinsics& K, const cv::Vec3d& X_cam, double* u_px, double* v_px,
                    double min_depth_m = 1e-6) {
  if (X_cam[2] <= min_depth_m) return false;
  *u_px = K.fx_px * X_cam[0] / X_cam[2] + K.cx_px;
  *v_px = K.fy_px * X_cam[1] / X_cam[2] + K.cy_px;
  return true;
}

// Statistics of reprojecting a depth map of frame a into frame b (poses camera-to-world): for every
// valid pixel of a that lands inside b on a valid depth of b, the relative difference between the
// transformed depth and b's depth at the nearest pixel. How tests and `rayfusion data` check poses.
struct ReprojectionStats {
  int64_t num_compared = 0;
  double median_relative_error = 0.0;  // |z_ab - z_b| / z_b, median
  double mean_relative_error = 0.0;
};
ReprojectionStats ReprojectDepth(const cv::Mat& depth_a_m, const Intrinsics& K_a, const Pose& T_a,
                                 const cv::Mat& depth_b_m, const Intrinsics& K_b, const Pose& T_b,
                                 int pixel_stride = 2);

}  // namespace rayfusion
