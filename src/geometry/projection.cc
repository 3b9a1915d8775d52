#include "geometry/projection.h"

#include <algorithm>
#include <cmath>

#include "core/error.h"

namespace rayfusion {

ReprojectionStats ReprojectDepth(const cv::Mat& depth_a_m, const Intrinsics& K_a, const Pose& T_a,
                                 const cv::Mat& depth_b_m, const Intrinsics& K_b, const Pose& T_b,
                                 int pixel_stride) {
  RAYFUSION_CHECK(depth_a_m.type() == CV_32F && depth_b_m.type() == CV_32F, "ReprojectDepth: depth maps must be CV_32F metres");
  const Pose a_to_b = T_b.Inverse() * T_a;
  std::vector<double> errors;
  for (int v = 0; v < depth_a_m.rows; v += pixel_stride) {
    for (int u = 0; u < depth_a_m.cols; u += pixel_stride) {
      const float z = depth_a_m.at<float>(v, u);
      if (!(z > 0)) continue;
      const cv::Vec3d Xb = a_to_b.Transform(BackProject(K_a, u, v, z));
      double ub, vb;
      if (!Project(K_b, Xb, &ub, &vb)) continue;
      const int iu = static_cast<int>(std::lround(ub)), iv = static_cast<int>(std::lround(vb));
      if (iu < 0 || iv < 0 || iu >= depth_b_m.cols || iv >= depth_b_m.rows) continue;
      const float zb = depth_b_m.at<float>(iv, iu);
      if (!(zb > 0)) continue;
      errors.push_back(std::abs(Xb[2] - zb) / zb);
    }
  }
  ReprojectionStats stats;
  stats.num_compared = static_cast<int64_t>(errors.size());
  if (errors.empty()) return stats;
  double sum = 0;
  for (double e : errors) sum += e;
  stats.mean_relative_error = sum / errors.size();
  std::nth_element(errors.begin(), errors.begin() + errors.size() / 2, errors.end());
  stats.median_relative_error = errors[errors.size() / 2];
  return stats;
}

}  // namespace rayfusion
