#include "models/unet3d.h"

#include "core/error.h"
#include "models/compute_precision.h"
#include "models/kernels/volume_ops.h"
#include "models/volume_layout.h"

namespace rayfusion {

UNet3dImpl::UNet3dImpl(int64_t in_channels, const std::vector<int64_t>& feature_maps, int64_t out_channels) {
  RAYFUSION_CHECK(!feature_maps.empty(), "model.cost_volume.unet_channels: need at least one level");
  encoders = register_module("encoders", torch::nn::ModuleList());
  decoders = register_module("decoders", torch::nn::ModuleList());
  int64_t previous = in_channels;
  for (int64_t f : feature_maps) {
    encoders->push_back(torch::nn::Sequential(Pseudo3dConv(previous, f), Pseudo3dConv(f, f)));
    previous = f;
  }
  for (int64_t l = static_cast<int64_t>(feature_maps.size()) - 2; l >= 0; --l) {
    const int64_t f = feature_maps[l];
    decoders->push_back(torch::nn::Sequential(Pseudo3dConv(f + feature_maps[l + 1], f), Pseudo3dConv(f, f)));
  }
  final_conv = register_module("final_conv", torch::nn::Conv3d(torch::nn::Conv3dOptions(feature_maps[0], out_channels, 1)));
}

namespace {
// The convs of a level one after the other, each input released as soon as the next conv has it. At
// inference nothing else holds these tensors, so the step's peak memory drops by a volume or two.
torch::Tensor RunLevel(torch::nn::SequentialImpl& level, torch::Tensor x) {
  for (auto& conv : level) x = conv.forward(x);
  return x;
}
}  // namespace

torch::Tensor UNet3dImpl::forward(torch::Tensor x) {
  std::vector<torch::Tensor> parts;
  parts.push_back(std::move(x));
  return ForwardBlocks(std::move(parts));
}

torch::Tensor UNet3dImpl::ForwardBlocks(std::vector<torch::Tensor> parts) {
  // Channels-last throughout (volume_layout.h): the pseudo-3D convs run as 2D convs on views. In bf16
  // inference every activation stays bf16 (compute_precision.h): one cast in here, and the output stays
  // bf16 for the fusion and the depth regression.
  RAYFUSION_CHECK(!parts.empty(), "U-Net: no input");
  const bool bf16_inference = InferenceInBf16(parts[0]);
  if (bf16_inference) {
    for (torch::Tensor& part : parts) part = part.to(torch::kBFloat16);
  }
  std::vector<torch::Tensor> skips;
  torch::nn::SequentialImpl& first_level = *encoders[0]->as<torch::nn::Sequential>();
  torch::Tensor y = first_level[0]->as<Pseudo3dConvImpl>()->ForwardBlocks(parts);
  parts.clear();  // y holds what the first conv needed alone
  for (size_t i = 1; i < first_level.size(); ++i) y = first_level[i]->as<Pseudo3dConvImpl>()->forward(y);
  skips.push_back(y);
  for (size_t l = 1; l < encoders->size(); ++l) {
    y = RunLevel(*encoders[l]->as<torch::nn::Sequential>(), kernels::MaxPoolVolume2(y));
    skips.push_back(y);
  }
  skips.pop_back();  // the deepest level's output is y itself
  for (size_t j = 0; j < decoders->size(); ++j) {
    torch::Tensor skip = std::move(skips.back());
    skips.pop_back();
    torch::Tensor input = kernels::CatSkipAndUpsampled(skip, y);
    skip.reset();
    y.reset();
    y = RunLevel(*decoders[j]->as<torch::nn::Sequential>(), std::move(input));
  }
  return PointwiseConv3d(y, final_conv->weight, final_conv->bias);  // in the activations' type
}

}  // namespace rayfusion
