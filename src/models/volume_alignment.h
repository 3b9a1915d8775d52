// Alignment, the first step of F: inverse-warps the previous fused volume V'_{t-1} into the current frame.
// For voxel (u, v, i) of frame t (1/4-resolution intrinsics): X = d_i K^-1 [u v 1]^T,
// X' = T_{t-1}^-1 T_t X, (u', v') = projection of X', i' = (z' - d_min)/step; trilinear grid_sample
// (align_corners = true, normalised so that integer voxel coordinates map exactly), zeros outside.
#pragma once

#include <torch/torch.h>

#include "geometry/depth_planes.h"

namespace rayfusion {

// K at H x W (B x 3 x 3) -> K of the H/4 x W/4 volume: fx/4, fy/4, cx' = (cx + 0.5)/4 - 0.5 (pixel
// centres at integer coordinates, Intrinsics::Scaled(0.25, 0.25)).
torch::Tensor QuarterIntrinsics(const torch::Tensor& K);

// Rigid inverse of B x 4 x 4 camera-to-world matrices.
torch::Tensor RigidInverse(const torch::Tensor& T);

struct AlignedVolume {
  torch::Tensor volume;  // B x C x D x h x w: V'_{t-1} seen from frame t, 0 where invalid
  torch::Tensor mask;    // B x 1 x D x h x w, float 0/1: the voxel samples the previous frustum and depth
                         // range, in front of the previous camera
};

// previous: B x C x D x h x w living in camera `previous_cam_to_world` (B x 4 x 4); current camera
// `current_cam_to_world`; K_quarter: B x 3 x 3 intrinsics of the volume grid (QuarterIntrinsics).
AlignedVolume AlignVolume(const torch::Tensor& previous, const torch::Tensor& previous_cam_to_world,
                          const torch::Tensor& current_cam_to_world, const torch::Tensor& K_quarter,
                          const DepthPlanes& planes);

}  // namespace rayfusion
