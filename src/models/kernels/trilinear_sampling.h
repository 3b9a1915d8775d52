// Trilinear sampling of a volume at voxel coordinates, as one op: the alignment's resampling of the
// previous fused volume (volume_alignment.h). grid_sample's 3D CPU kernel is not vectorised over channels
// (150-380 ms at 384 x 512) while channels-last voxels are contiguous: the kernel sums each output voxel's
// 8 corners over its C channels at once. Backward (the volume's gradient): each valid voxel's gradient
// spread over its corners with the sampling weights.
#pragma once

#include <torch/torch.h>

namespace rayfusion {
namespace kernels {

// F::grid_sample(volume, grid, bilinear, zeros padding, align_corners = true) times `valid`, with the grid
// given in voxels of `volume`: volume B x C x D x h x w (any layout), x, y, z B x D' x h' x w' float32 (x =
// column, y = row, z = plane), valid B x D' x h' x w' bool (false = output 0). Returns B x C x D' x h' x w'
// (ChannelsLast3d from the kernels; bf16 for a bf16 volume, read as it is and summed in float).
// Dispatch: the kernels on the CPU outside the tracer for float32 or bf16 volumes without gradients, and for
// float32 with gradients (system.cpu_training_kernels on; the volume's gradient only, so coordinates that
// need one take the torch ops); the torch ops otherwise (kernel_path.h).
torch::Tensor SampleVolumeTrilinear(const torch::Tensor& volume, const torch::Tensor& x, const torch::Tensor& y,
                                    const torch::Tensor& z, const torch::Tensor& valid);

}  // namespace kernels
}  // namespace rayfusion
