// Hand-written CPU kernels for the steps of a frame that LibTorch 1.13 runs far below the machine's speed:
//  - the core of per-ray attention, softmax(q k^T * scale) v for every ray and head in one pass over the
//    ray's D x C tokens. The torch-op path runs D x D matmuls of (rays * heads) tiny matrices (16 x 8)
//    through batched GEMM: 250-870 ms per attention block at 384 x 512 on 2 cores for ~0.1 GFLOP of work.
//  - trilinear sampling of the previous fused volume for the alignment; grid_sample's 3D CPU kernel is
//    not vectorised over channels (150-380 ms at 384 x 512) while channels-last voxels are contiguous.
//  - NLSPN's 18 propagation steps, each a grid_sample of the depth at 8 neighbours (220 ms in all at
//    384 x 512); the kernel samples in place, one pass over the image per step, with AVX-512 gathers.
//  - the U-Net's upsample-and-concatenate and 2x2x2 max pool on channels-last volumes, the fusion's add +
//    LayerNorm and an in-place ELU.
// The inference kernels have no autograd and no tracer support: the model uses them for plain CPU float
// inference (UseCpuInferenceKernel) and keeps the torch ops for TorchScript export; kernel_autograd.h
// gives the training ones their gradients. Tests check that both paths agree. The per-pixel kernels at
// full resolution are in full_resolution_kernels.h.
#pragma once

#include <torch/torch.h>

#include <array>

namespace rayfusion {

// True when the kernels may replace the torch ops for `t`: CPU float32, gradients off and not being
// traced (so the result needs no graph).
bool UseCpuInferenceKernel(const torch::Tensor& q);
// The same for the kernels that also take bf16 volumes (bf16 inference keeps the U-Net's activations in
// bf16 between its convolutions, compute_precision.h): MaxPoolVolume2Cpu, CatUpsampledNearestCpu and
// EluInPlaceCpu.
bool UseCpuVolumeInferenceKernel(const torch::Tensor& t);

}  // namespace rayfusion
