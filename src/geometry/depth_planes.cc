#include "geometry/depth_planes.h"

#include <torch/torch.h>

#include <algorithm>
#include <cmath>

#include "core/config.h"
#include "core/error.h"
#include "core/option_binder.h"

namespace rayfusion {

DepthPlanes::DepthPlanes(double depth_min_m, double depth_max_m, int64_t num_planes)
    : depth_min_m_(depth_min_m), depth_max_m_(depth_max_m), num_planes_(num_planes) {
  RAYFUSION_CHECK(std::isfinite(depth_min_m) && std::isfinite(depth_max_m) && depth_min_m >= 0 && depth_max_m > depth_min_m,
                  "depth planes: need 0 <= depth_min_m < depth_max_m, got ", depth_min_m, " and ", depth_max_m);
  RAYFUSION_CHECK(num_planes >= 2, "depth planes: need at least 2 planes, got ", num_planes);
  step_m_ = (depth_max_m - depth_min_m) / static_cast<double>(num_planes - 1);
}

void DepthPlaneOptions::Bind(OptionBinder& b) {
  b.Int("model.num_planes", &num_planes, "D, depth hypothesis planes (paper: 16)", 2, 512);
  b.Real("model.depth_min_m", &depth_min_m, "d_min, depth of plane 0 in metres (paper ScanNet/VOID 0.001, KITTI 0.1)", 0.0, 1e6);
  b.Real("model.depth_max_m", &depth_max_m, "d_max, depth of plane D-1 in metres (paper ScanNet 10, VOID 6, KITTI 90)", 1e-3, 1e6);
}

DepthPlanes DepthPlanes::FromConfig(const Config& cfg) {
  const DepthPlaneOptions o = ReadOptions<DepthPlaneOptions>(cfg);
  return DepthPlanes(o.depth_min_m, o.depth_max_m, o.num_planes);
}

int64_t DepthPlanes::Nearest(double depth_m) const {
  const double i = std::round(Coordinate(depth_m));
  return static_cast<int64_t>(std::clamp(i, 0.0, static_cast<double>(num_planes_ - 1)));
}

DepthPlanes::Interpolation DepthPlanes::Interpolate(double depth_m) const {
  const double c = std::clamp(Coordinate(depth_m), 0.0, static_cast<double>(num_planes_ - 1));
  Interpolation out;
  out.lower = std::min(static_cast<int64_t>(std::floor(c)), num_planes_ - 1);
  out.upper = std::min(out.lower + 1, num_planes_ - 1);
  out.weight_upper = out.upper == out.lower ? 0.0 : c - static_cast<double>(out.lower);
  out.weight_lower = 1.0 - out.weight_upper;
  return out;
}

torch::Tensor DepthPlanes::DepthsTensor(const torch::TensorOptions& options) const {
  return torch::arange(num_planes_, torch::TensorOptions().dtype(torch::kFloat64))
      .mul(step_m_)
      .add(depth_min_m_)
      .to(options);
}

}  // namespace rayfusion
