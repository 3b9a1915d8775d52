#include "models/pseudo3d_conv.h"

#include "core/error.h"
#include "models/compute_precision.h"
#include "models/conv_batch_norm.h"
#include "models/kernels/batch_norm_activation.h"
#include "models/volume_layout.h"

namespace rayfusion {

namespace F = torch::nn::functional;

Pseudo3dConvImpl::Pseudo3dConvImpl(int64_t in_channels, int64_t out_channels) {
  // No conv bias: the BatchNorm right after it has its own shift.
  conv1 = register_module("conv1", torch::nn::Conv3d(torch::nn::Conv3dOptions(in_channels, out_channels, {1, 3, 3})
                                                         .padding({0, 1, 1})
                                                         .bias(false)));
  bn1 = register_module("bn1", SyncBatchNorm2d(out_channels));
  conv2 = register_module("conv2", torch::nn::Conv3d(torch::nn::Conv3dOptions(out_channels, out_channels, {3, 1, 1})
                                                         .padding({1, 0, 0})
                                                         .bias(false)));
  bn2 = register_module("bn2", SyncBatchNorm2d(out_channels));
}

torch::Tensor Pseudo3dConvImpl::forward(const torch::Tensor& x) {
  // bf16 inference: the activation between the two convs stays bf16 (the U-Net's are all bf16 already).
  if (InferenceInBf16(x)) return forward(x.to(torch::kBFloat16)).to(x.scalar_type());
  const int64_t B = x.size(0), h = x.size(3), w = x.size(4);
  // Channels-last weights: LibTorch's channels-last conv2d is fastest with both operands in that layout.
  const torch::Tensor w1 = conv1->weight.squeeze(2).contiguous(at::MemoryFormat::ChannelsLast);  // Co x Ci x 3 x 3
  const torch::Tensor y =
      ConvBatchNormActivation(PlaneView(x), w1, F::Conv2dFuncOptions().padding({1, 1}), *bn1, NormActivation::kElu);
  return AlongRays(y, B, h, w);
}

torch::Tensor Pseudo3dConvImpl::AlongRays(const torch::Tensor& y, int64_t B, int64_t h, int64_t w) {
  const torch::Tensor w2 = conv2->weight.squeeze(4).contiguous(at::MemoryFormat::ChannelsLast);  // Co x Co x 3 x 1
  const torch::Tensor z = ConvBatchNormActivation(RayView(FromPlaneView(y, B)), w2, F::Conv2dFuncOptions().padding({1, 0}),
                                                  *bn2, NormActivation::kElu);
  return FromRayView(z, h, w);
}

torch::Tensor Pseudo3dConvImpl::ForwardBlocks(const std::vector<torch::Tensor>& parts) {
  const torch::Tensor w1 = conv1->weight.squeeze(2);  // Co x Ci x 3 x 3
  std::vector<torch::Tensor> volumes, maps, volume_weights, map_weights;
  int64_t channel = 0;
  for (const torch::Tensor& part : parts) {
    RAYFUSION_CHECK(part.dim() == 4 || part.dim() == 5, "pseudo-3D conv: an input block of ", part.sizes(),
                    " is neither a volume (B x c x D x h x w) nor a plane-invariant map (B x c x h x w)");
    RAYFUSION_CHECK(channel + part.size(1) <= w1.size(1), "pseudo-3D conv: the input blocks have more than the ",
                    w1.size(1), " input channels of the conv");
    (part.dim() == 5 ? volumes : maps).push_back(part);
    (part.dim() == 5 ? volume_weights : map_weights).push_back(w1.narrow(1, channel, part.size(1)));
    channel += part.size(1);
  }
  RAYFUSION_CHECK(channel == w1.size(1), "pseudo-3D conv: the input blocks have ", channel, " channels, the conv ",
                  w1.size(1));
  RAYFUSION_CHECK(!volumes.empty(), "pseudo-3D conv: no input block varies along the planes");
  const torch::Tensor volume = ToChannelsLast3d(volumes.size() == 1 ? volumes[0] : CatChannels(volumes));
  if (maps.empty()) return forward(volume);
  const int64_t B = volume.size(0), D = volume.size(2), h = volume.size(3), w = volume.size(4);
  const torch::Tensor map = (maps.size() == 1 ? maps[0] : torch::cat(maps, 1)).contiguous(at::MemoryFormat::ChannelsLast);
  RAYFUSION_CHECK(map.size(0) == B && map.size(2) == h && map.size(3) == w, "pseudo-3D conv: a plane-invariant map of ",
                  map.sizes(), " does not match the volume's ", volume.sizes());
  torch::Tensor volume_weight = torch::cat(volume_weights, 1), map_weight = torch::cat(map_weights, 1);
  const F::Conv2dFuncOptions options = F::Conv2dFuncOptions().padding({1, 1});
  torch::Tensor y;  // (B D) x Co x h x w
  if (!FoldsBatchNorm(volume, *bn1)) {
    const torch::Tensor per_plane = PrecisionConv2d(PlaneView(volume), volume_weight.contiguous(at::MemoryFormat::ChannelsLast), options);
    const torch::Tensor shared = PrecisionConv2d(map, map_weight.contiguous(at::MemoryFormat::ChannelsLast), options);
    y = kernels::BatchNormActivation((per_plane.unflatten(0, {B, D}) + shared.unsqueeze(1)).flatten(0, 1), *bn1,
                            NormActivation::kElu);
  } else {
    // bn1 folded into both convs (conv_batch_norm.h), its shift the map conv's bias: one add per voxel.
    const auto [scale, shift] = InferenceScaleShift(*bn1);
    volume_weight = (volume_weight * scale.view({-1, 1, 1, 1})).contiguous(at::MemoryFormat::ChannelsLast);
    map_weight = (map_weight * scale.view({-1, 1, 1, 1})).contiguous(at::MemoryFormat::ChannelsLast);
    // The map's conv broadcast over the planes first, then the volume's conv adds itself to it and applies
    // the ELU in the same pass (fused_conv.h): one write of the output instead of write, add and ELU passes.
    const torch::Tensor planes = PlaneView(volume);
    const torch::Tensor shared = PrecisionConv2d(map, map_weight, F::Conv2dFuncOptions(options).bias(shift));
    torch::Tensor sum = torch::empty({B * D, shared.size(1), h, w}, shared.options()
                                                                       .dtype(ConvComputeType(planes, volume_weight))
                                                                       .memory_format(at::MemoryFormat::ChannelsLast));
    sum.unflatten(0, {B, D}).copy_(shared.unsqueeze(1));
    y = PrecisionConv2dActivation(planes, volume_weight, options, ConvActivation::kElu, sum);
  }
  return AlongRays(y, B, h, w);
}

}  // namespace rayfusion
