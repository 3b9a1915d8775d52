// The U-Net's volume ops on channels-last volumes, each one op: the decoder's upsample-and-concatenate (with
// a backward), the encoder's 2 x 2 x 2 max pool, and an in-place ELU. The torch ops copy the volumes
// between layouts around each (the concatenation's input alone ~50 ms at 384 x 512); the kernels read and
// write the channels-last voxels once, float or bf16 (bf16 inference keeps the U-Net's activations bf16).
#pragma once

#include <torch/torch.h>

namespace rayfusion {
namespace kernels {

// cat(skip, nearest-upsampled coarse) along channels: CatChannels({skip, UpsampleNearestVolume(coarse, skip's
// D x h x w)}) (volume_layout.h), ATen's nearest source indices; B x (Cs + Cc) x D x h x w, ChannelsLast3d.
// Dispatch: the kernel on the CPU outside the tracer for float32 or bf16 volumes of one type without
// gradients, and for float32 with gradients (system.cpu_training_kernels on; the backward sums each coarse
// voxel's fine gradients, as upsample_nearest3d's); the torch ops otherwise (kernel_path.h).
torch::Tensor CatSkipAndUpsampled(const torch::Tensor& skip, const torch::Tensor& coarse);

// max_pool3d(kernel 2, stride 2, ceil_mode) of a B x C x D x h x w volume: B x C x ceil(D/2) x ceil(h/2) x
// ceil(w/2), ChannelsLast3d; NaN propagates as in max_pool2d. Dispatch: the kernel (no indices, no
// gradient) for CPU float32 or bf16 volumes without gradients outside the tracer; the torch ops (a 2D
// pooling per plane, then one along the rays) otherwise.
torch::Tensor MaxPoolVolume2(const torch::Tensor& volume);

// ELU (alpha 1) of t in place. Dispatch: the kernel (the attention's exp) for a CPU float32 or bf16 tensor
// whose elements are dense in memory (any memory format), gradients off, outside the tracer;
// torch::elu_ otherwise.
torch::Tensor& EluInPlace(torch::Tensor& t);

}  // namespace kernels
}  // namespace rayfusion
