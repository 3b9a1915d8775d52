// Channels-last volumes. The cost volume and the fused volume are B x C x D x h x w tensors stored
// ChannelsLast3d (memory order B, D, h, w, C). Why: in that order both halves of a pseudo-3D conv are 2D
// convolutions on zero-copy views (PlaneView for the (1,3,3) spatial conv, RayView for the (3,1,1) conv
// along the planes), which LibTorch runs channels-last much faster than Conv3d with these kernels
// (measured 2-4x on 2 cores), and the per-ray tokens of ray fusion are the same memory seen as
// B x D x (h w) x C (TokenView). The helpers below keep that layout through pooling, upsampling and
// concatenation, which LibTorch would otherwise silently turn back into NCDHW copies. All are plain
// differentiable torch ops (training and TorchScript tracing see ordinary ops); the U-Net's max pool and
// upsample-and-concatenate, which have kernels, are ops in kernels/volume_ops.h.
#pragma once

#include <torch/torch.h>

#include <vector>

namespace rayfusion {

// x (B x C x D x h x w, any strides) stored ChannelsLast3d; no copy when it already is.
torch::Tensor ToChannelsLast3d(const torch::Tensor& x);

// (B D) x C x h x w channels-last view of a ChannelsLast3d volume: one 2D image per plane.
torch::Tensor PlaneView(const torch::Tensor& volume);
// Inverse of PlaneView: (B D) x C x h x w channels-last -> B x C x D x h x w ChannelsLast3d.
torch::Tensor FromPlaneView(const torch::Tensor& planes, int64_t batch);

// B x C x D x (h w) channels-last view of a ChannelsLast3d volume: a 2D image whose rows are the planes.
torch::Tensor RayView(const torch::Tensor& volume);
// Inverse of RayView for a volume h x w.
torch::Tensor FromRayView(const torch::Tensor& rays, int64_t h, int64_t w);

// B x D x (h w) x C view of a ChannelsLast3d volume: the D tokens of every ray (pixel), C channels each.
torch::Tensor TokenView(const torch::Tensor& volume);
// Inverse of TokenView: contiguous B x D x (h w) x C -> B x C x D x h x w ChannelsLast3d (no copy).
torch::Tensor FromTokenView(const torch::Tensor& tokens, int64_t h, int64_t w);

// Nearest upsampling (F::interpolate kNearest) to D x h x w, ChannelsLast3d in and out.
torch::Tensor UpsampleNearestVolume(const torch::Tensor& volume, const std::vector<int64_t>& size_dhw);
// torch::cat(parts, 1) of volumes, giving a ChannelsLast3d volume (one copy, as cat always makes).
torch::Tensor CatChannels(const std::vector<torch::Tensor>& parts);
// A 1x1x1 Conv3d (weight C_out x C_in x 1 x 1 x 1, optional bias) as a matrix product over channels;
// ChannelsLast3d out.
torch::Tensor PointwiseConv3d(const torch::Tensor& volume, const torch::Tensor& weight, const torch::Tensor& bias);

// linear(tokens) over the last dim of contiguous B x D x P x C tokens, run as a 1x1 channels-last
// convolution on the B x C x D x P view: oneDNN's 1x1 conv does this (B D P) x C_in x C_out product
// ~4x faster than the BLAS GEMM behind torch::nn::Linear for these skinny shapes (C = 32..128).
// Returns contiguous B x D x P x C_out; with `elu`, ELU (alpha 1) of it (the fusion FFN's hidden layer).
torch::Tensor TokenLinear(const torch::Tensor& tokens, const torch::nn::Linear& linear, bool elu = false);

}  // namespace rayfusion
