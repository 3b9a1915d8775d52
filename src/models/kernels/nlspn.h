// NLSPN's refinement (nlspn.h) as three ops: the TGASS affinities from the guidance convs' output, the
// propagation, and the support window's bounds. The torch ops run each as a chain of full-resolution
// elementwise ops and grid_samples (the 18 propagation steps alone ~220 ms at 384 x 512, each a
// grid_sample of the depth at 8 neighbours through a B x 8H x W x 2 grid); the kernels take one pass per
// step or map. Affinities and propagation have hand-written backward kernels.
#pragma once

#include <torch/torch.h>

#include <cstdint>

namespace rayfusion {
namespace kernels {

// The 3 x 3 grid around a pixel without its centre: neighbour k at (dy, dx) = (kNlspnDy[k], kNlspnDx[k]).
inline constexpr int kNlspnDy[8] = {-1, -1, -1, 0, 0, 1, 1, 1};
inline constexpr int kNlspnDx[8] = {-1, 0, 1, -1, 1, -1, 0, 1};

// TGASS from the conv output `guidance` (B x 24 x H x W, any layout: channels 2k, 2k + 1 the offset (dy,
// dx) of neighbour k in pixels, 16 + k its raw affinity), the confidence (B x 1 x H x W, sampled bilinearly
// at each neighbour with zeros outside the image) and gamma (1 element): a_k = tanh(raw_k) / (8 gamma +
// 1e-8) * confidence(p_k), divided by max(1, sum |a_k|), centre = 1 - sum a_k. Returns the weights B x 9 x
// H x W (8 neighbours, then the centre) and the neighbours' pixel coordinates pos_x, pos_y (B x 8 x H x W).
// Dispatch: the kernels (gradients for guidance, confidence and gamma) where a kernel fits the guidance
// (kernel_path.h KernelFits: CPU float32, not traced, system.cpu_training_kernels with gradients on); the
// torch ops otherwise.
struct NlspnAffinityMaps {
  torch::Tensor weights, pos_x, pos_y;
  torch::Tensor grid;  // the torch ops' sampling grid of the neighbours (B x 8H x W x 2), for NlspnPropagate
};
NlspnAffinityMaps NlspnAffinities(const torch::Tensor& guidance, const torch::Tensor& confidence,
                                  const torch::Tensor& gamma);

// `iterations` steps of depth <- centre * depth + sum_k affinity_k * bilinear(depth at (pos_x_k, pos_y_k),
// border padding), then depth <- sparse where sparse > 0 (when sparse_depth_m is defined). depth_m, centre,
// sparse_depth_m: B x 1 x H x W; affinity, pos_x, pos_y: B x 8 x H x W. A coordinate that border padding
// clamps passes no gradient, as grid_sample's. `grid`: NlspnAffinityMaps::grid where the positions come from
// the torch ops' affinities (their one grid then carries both ops' position gradients), else undefined. Dispatch: the kernels for CPU float32 outside the tracer
// without gradients, and with them where system.cpu_training_kernels is on (gradients for depth, affinity,
// centre and the positions; the steps' inputs kept instead of autograd's per-step graph); the torch ops
// otherwise.
torch::Tensor NlspnPropagate(const torch::Tensor& depth_m, const torch::Tensor& affinity, const torch::Tensor& centre,
                             const torch::Tensor& pos_x, const torch::Tensor& pos_y, const torch::Tensor& sparse_depth_m,
                             int64_t iterations, const torch::Tensor& grid = {});

// grid_sample's grid (x, y normalised, align_corners) of the neighbours' pixel coordinates pos_x, pos_y
// (B x 8 x H x W): B x 8H x W x 2, the 8 neighbours' rows stacked. For the torch-op paths.
torch::Tensor NlspnNeighbourGrid(const torch::Tensor& pos_x, const torch::Tensor& pos_y);

// The range of `coarse_m` and of the valid sparse samples (`sparse_depth_m` > 0) over the window_px x
// window_px window (odd; clipped at the image border) around each pixel, all B x 1 x H x W, without
// gradients: the kernel in one pass, the window's maximum separably (a column pass into a row buffer, then
// the row); the torch ops as max pooling. A NaN in coarse_m propagates to the bounds of its windows, as
// max_pool2d's does. Dispatch: the kernel where one fits coarse_m (KernelFits) and the samples are on the CPU.
struct SupportBounds {
  torch::Tensor lower_m, upper_m;
};
SupportBounds LocalSupportBounds(const torch::Tensor& coarse_m, const torch::Tensor& sparse_depth_m, int64_t window_px);

}  // namespace kernels
}  // namespace rayfusion
