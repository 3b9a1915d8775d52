#include "models/unet3d.h"

#include "core/error.h"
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

torch::Tensor UNet3dImpl::forward(const torch::Tensor& x) {
  // Channels-last throughout (volume_layout.h): the pseudo-3D convs run as 2D convs on views.
  std::vector<torch::Tensor> skips;
  torch::Tensor y = ToChannelsLast3d(x);
  for (size_t l = 0; l < encoders->size(); ++l) {
    if (l > 0) y = MaxPoolVolume2(y);
    y = encoders[l]->as<torch::nn::Sequential>()->forward(y);
    skips.push_back(y);
  }
  for (size_t j = 0; j < decoders->size(); ++j) {
    const torch::Tensor& skip = skips[skips.size() - 2 - j];
    const torch::Tensor up = UpsampleNearestVolume(y, {skip.size(2), skip.size(3), skip.size(4)});
    y = decoders[j]->as<torch::nn::Sequential>()->forward(CatChannels({skip, up}));
  }
  return PointwiseConv3d(y, final_conv->weight, final_conv->bias);
}

}  // namespace rayfusion
