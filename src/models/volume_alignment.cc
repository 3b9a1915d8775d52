#include "models/volume_alignment.h"

#include "core/error.h"
#include "models/kernels/trilinear_sampling.h"

namespace rayfusion {

using torch::indexing::Slice;

torch::Tensor QuarterIntrinsics(const torch::Tensor& K) {
  RAYFUSION_CHECK(K.dim() == 3 && K.size(1) == 3 && K.size(2) == 3, "K: expected B x 3 x 3, got ", K.sizes());
  torch::Tensor Kq = K.clone();
  Kq.index({Slice(), 0, 0}).mul_(0.25);
  Kq.index({Slice(), 1, 1}).mul_(0.25);
  Kq.index({Slice(), 0, 2}).add_(0.5).mul_(0.25).sub_(0.5);
  Kq.index({Slice(), 1, 2}).add_(0.5).mul_(0.25).sub_(0.5);
  return Kq;
}

torch::Tensor RigidInverse(const torch::Tensor& T) {
  const torch::Tensor R = T.index({Slice(), Slice(0, 3), Slice(0, 3)});
  const torch::Tensor t = T.index({Slice(), Slice(0, 3), Slice(3, 4)});
  const torch::Tensor Rt = R.transpose(1, 2);
  torch::Tensor inv = torch::zeros_like(T);
  inv.index_put_({Slice(), Slice(0, 3), Slice(0, 3)}, Rt);
  inv.index_put_({Slice(), Slice(0, 3), Slice(3, 4)}, -torch::matmul(Rt, t));
  inv.index_put_({Slice(), 3, 3}, 1.0);
  return inv;
}

AlignedVolume AlignVolume(const torch::Tensor& previous, const torch::Tensor& previous_cam_to_world,
                          const torch::Tensor& current_cam_to_world, const torch::Tensor& K_quarter,
                          const DepthPlanes& planes) {
  RAYFUSION_CHECK(previous.dim() == 5, "alignment: previous volume must be B x C x D x h x w, got ", previous.sizes());
  const int64_t B = previous.size(0), D = previous.size(2), h = previous.size(3), w = previous.size(4);
  RAYFUSION_CHECK(D == planes.size(), "alignment: volume has ", D, " planes, the model ", planes.size());
  for (const torch::Tensor* T : {&previous_cam_to_world, &current_cam_to_world}) {
    RAYFUSION_CHECK(T->dim() == 3 && T->size(0) == B && T->size(1) == 4 && T->size(2) == 4,
                    "alignment: poses must be B x 4 x 4 with B = ", B, ", got ", T->sizes());
  }
  const auto opts = previous.options();
  // Geometry in float32 whatever the volume's dtype: voxel coordinates must be exact to ~1e-5.
  const auto f32 = opts.dtype(torch::kFloat32);
  const torch::Tensor K = K_quarter.to(f32);
  const torch::Tensor relative = torch::matmul(RigidInverse(previous_cam_to_world.to(f32)), current_cam_to_world.to(f32));
  const torch::Tensor R = relative.index({Slice(), Slice(0, 3), Slice(0, 3)});  // B x 3 x 3
  const torch::Tensor t = relative.index({Slice(), Slice(0, 3), Slice(3, 4)});  // B x 3 x 1

  // Rays K^-1 [u v 1] of the current grid: B x 3 x (h w).
  const torch::Tensor v = torch::arange(h, f32).view({h, 1}).expand({h, w}).reshape({1, h * w});
  const torch::Tensor u = torch::arange(w, f32).view({1, w}).expand({h, w}).reshape({1, h * w});
  const torch::Tensor fx = K.index({Slice(), 0, 0}).view({B, 1}), fy = K.index({Slice(), 1, 1}).view({B, 1});
  const torch::Tensor cx = K.index({Slice(), 0, 2}).view({B, 1}), cy = K.index({Slice(), 1, 2}).view({B, 1});
  const torch::Tensor rays = torch::stack({(u - cx) / fx, (v - cy) / fy, torch::ones({B, h * w}, f32)}, 1);
  // X' = d_i R ray + t, for every plane: B x 3 x D x (h w).
  const torch::Tensor depths = planes.DepthsTensor(f32).view({1, 1, D, 1});
  const torch::Tensor X = torch::matmul(R, rays).unsqueeze(2) * depths + t.unsqueeze(3);
  const torch::Tensor x = X.select(1, 0), y = X.select(1, 1), z = X.select(1, 2);  // B x D x hw
  constexpr double kMinDepth = 1e-6;
  const torch::Tensor in_front = z > kMinDepth;
  const torch::Tensor z_safe = torch::where(in_front, z, torch::ones_like(z));
  const torch::Tensor u_prev = fx.unsqueeze(1) * x / z_safe + cx.unsqueeze(1);
  const torch::Tensor v_prev = fy.unsqueeze(1) * y / z_safe + cy.unsqueeze(1);
  const torch::Tensor i_prev = (z - planes.depth_min_m()) / planes.step_m();
  // Inside the previous grid up to a float tolerance, so that an identity warp keeps its border voxels.
  constexpr double kTol = 1e-3;
  auto inside = [&](const torch::Tensor& c, int64_t size) { return (c >= -kTol) & (c <= size - 1 + kTol); };
  const torch::Tensor valid = in_front & inside(u_prev, w) & inside(v_prev, h) & inside(i_prev, D);

  const torch::Tensor mask = valid.view({B, 1, D, h, w}).to(opts.dtype());
  // One op (kernels/trilinear_sampling.h): the kernels on the CPU, grid_sample times the mask otherwise.
  auto grid_of = [&](const torch::Tensor& c) { return c.view({B, D, h, w}); };
  return {kernels::SampleVolumeTrilinear(previous, grid_of(u_prev), grid_of(v_prev), grid_of(i_prev), grid_of(valid)),
          mask};
}

}  // namespace rayfusion
