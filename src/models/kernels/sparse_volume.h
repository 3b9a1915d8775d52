// The cost volume's sparse part in "unshuffle" mode (cost_volume_builder.h SparseVolumeQuarter) as one op:
// from the sparse depth the B x 32 x D x H/4 x W/4 volume whose channel k < 16 is the occupancy of sub-pixel
// k = 4 row + col of each 4 x 4 block on the plane nearest to its sample and channel 16 + k the sample's
// offset from that plane in plane steps. The kernel writes once per sample instead of two full-resolution
// D-plane maps, their unshuffles and the concatenation.
#pragma once

#include <torch/torch.h>

#include "geometry/depth_planes.h"

namespace rayfusion {
namespace kernels {

// sparse_depth_m: B x 1 x H x W, H and W multiples of 4, 0 (or NaN, negative) = no sample. Returns
// ChannelsLast3d, the U-Net's layout. Dispatch: the kernel (its result carries no gradient, so in training
// too) where one fits the sparse depth (kernel_path.h KernelFits) and it needs no gradient; the torch ops
// (SparseOccupancyResidual, pixel_unshuffle, cat) otherwise.
torch::Tensor SparseVolumeUnshuffle(const torch::Tensor& sparse_depth_m, const DepthPlanes& planes);

}  // namespace kernels
}  // namespace rayfusion
