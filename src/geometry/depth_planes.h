// The depth-plane set: D hypothesis planes uniformly spaced in [d_min, d_max] (paper),
// d_i = d_min + i * step, step = (d_max - d_min) / (D - 1).
#pragma once

#include <cstdint>

namespace at {
class Tensor;
}
namespace c10 {
struct TensorOptions;
}

namespace rayfusion {

class Config;
class OptionBinder;

// model.num_planes, model.depth_min_m, model.depth_max_m (core/option_binder.h); the model's options bind
// the same keys without a doc (models/rayfusion_model.h).
struct DepthPlaneOptions {
  double depth_min_m = 0.001;
  double depth_max_m = 10.0;
  int64_t num_planes = 16;
  void Bind(OptionBinder& b);
};

class DepthPlanes {
 public:
  // Throws unless 0 <= d_min < d_max and num_planes >= 2.
  DepthPlanes(double depth_min_m, double depth_max_m, int64_t num_planes);
  // From model.depth_min_m, model.depth_max_m, model.num_planes (DepthPlaneOptions).
  static DepthPlanes FromConfig(const Config& cfg);

  int64_t size() const { return num_planes_; }
  double depth_min_m() const { return depth_min_m_; }
  double depth_max_m() const { return depth_max_m_; }
  double step_m() const { return step_m_; }
  double Depth(int64_t i) const { return depth_min_m_ + static_cast<double>(i) * step_m_; }

  // Continuous plane coordinate (d - d_min) / step (not clamped).
  double Coordinate(double depth_m) const { return (depth_m - depth_min_m_) / step_m_; }
  // round(Coordinate), clamped to [0, D-1].
  int64_t Nearest(double depth_m) const;

  // The two planes around a depth and their linear weights (the soft label of the CE loss); the depth is
  // clamped to [d_min, d_max] first. A depth exactly on plane i gives (i, 1) and (min(i+1, D-1), 0).
  struct Interpolation {
    int64_t lower = 0;
    double weight_lower = 1.0;
    int64_t upper = 0;
    double weight_upper = 0.0;
  };
  Interpolation Interpolate(double depth_m) const;

  // The D plane depths as a 1-D tensor (metres).
  at::Tensor DepthsTensor(const c10::TensorOptions& options) const;

 private:
  double depth_min_m_;
  double depth_max_m_;
  int64_t num_planes_;
  double step_m_;
};

}  // namespace rayfusion
