#include "models/rgbd_encoder.h"

#include "core/error.h"
#include "models/compute_precision.h"
#include "models/conv_batch_norm.h"

namespace rayfusion {

namespace F = torch::nn::functional;

namespace {
torch::nn::Conv2d Conv(int64_t in, int64_t out, int64_t kernel, int64_t stride, bool bias) {
  return torch::nn::Conv2d(
      torch::nn::Conv2dOptions(in, out, kernel).stride(stride).padding(kernel / 2).bias(bias));
}
}  // namespace

BasicBlock2dImpl::BasicBlock2dImpl(int64_t in_channels, int64_t out_channels, int64_t stride) {
  conv1 = register_module("conv1", Conv(in_channels, out_channels, 3, stride, false));
  bn1 = register_module("bn1", SyncBatchNorm2d(out_channels));
  conv2 = register_module("conv2", Conv(out_channels, out_channels, 3, 1, false));
  bn2 = register_module("bn2", SyncBatchNorm2d(out_channels));
  if (stride != 1 || in_channels != out_channels) {
    downsample = register_module(
        "downsample", torch::nn::Sequential(Conv(in_channels, out_channels, 1, stride, false),
                                            SyncBatchNorm2d(out_channels)));
  }
}

torch::Tensor BasicBlock2dImpl::forward(const torch::Tensor& x) {
  const torch::Tensor y = ConvBatchNormActivation(x, *conv1, *bn1, NormActivation::kRelu);
  if (downsample.is_empty()) return ConvBatchNormAddActivation(y, *conv2, *bn2, x, false, NormActivation::kRelu);
  const torch::Tensor shortcut =
      ConvBatchNorm(x, *downsample[0]->as<torch::nn::Conv2d>(), *downsample[1]->as<SyncBatchNorm2d>());
  return ConvBatchNormAddActivation(y, *conv2, *bn2, shortcut, true, NormActivation::kRelu);
}

RgbdEncoderImpl::RgbdEncoderImpl(int64_t in_channels, const std::vector<int64_t>& channels,
                                 int64_t feature_channels, int64_t blocks_per_stage)
    : feature_channels_(feature_channels) {
  RAYFUSION_CHECK(blocks_per_stage >= 1, "model.cost_volume.encoder_blocks must be >= 1, got ", blocks_per_stage);
  RAYFUSION_CHECK(channels.size() == 3, "model.cost_volume.encoder_channels: need 3 stage widths (1/1, 1/2, 1/4), got ",
                  channels.size());
  conv1 = register_module("conv1", Conv(in_channels, channels[0], 3, 1, false));
  bn1 = register_module("bn1", SyncBatchNorm2d(channels[0]));
  // Module names as torchvision's ResNet: layerN.0, layerN.1, ...
  auto stage = [&](int64_t in, int64_t out, int64_t stride) {
    torch::nn::Sequential blocks;
    blocks->push_back(BasicBlock2d(in, out, stride));
    for (int64_t b = 1; b < blocks_per_stage; ++b) blocks->push_back(BasicBlock2d(out, out, 1));
    return blocks;
  };
  layer1 = register_module("layer1", stage(channels[0], channels[0], 1));
  layer2 = register_module("layer2", stage(channels[0], channels[1], 2));
  layer3 = register_module("layer3", stage(channels[1], channels[2], 2));
  head1 = register_module("head1", Conv(channels[0], feature_channels, 1, 1, true));
  head2 = register_module("head2", Conv(channels[1], feature_channels, 1, 1, true));
  head3 = register_module("head3", Conv(channels[2], feature_channels, 1, 1, true));
}

torch::Tensor RgbdEncoderImpl::forward(const torch::Tensor& x) {
  torch::Tensor stem;
  {
    const Fp32Scope fp32;  // the input holds depth in metres (compute_precision.h)
    stem = ConvBatchNormActivation(x, *conv1, *bn1, NormActivation::kRelu);
  }
  // bf16 inference: the activations stay bf16 from here to the heads (compute_precision.h).
  if (InferenceInBf16(stem)) stem = stem.to(torch::kBFloat16);
  const torch::Tensor f1 = layer1->forward(stem);
  const torch::Tensor f2 = layer2->forward(f1);
  const torch::Tensor f4 = layer3->forward(f2);
  // Pool before the (linear) 1x1 heads: the same result as pooling after, at 1/16 of the cost.
  const torch::Tensor s1 = PrecisionConv(head1, F::avg_pool2d(f1, F::AvgPool2dFuncOptions(4)));
  const torch::Tensor s2 = PrecisionConv(head2, F::avg_pool2d(f2, F::AvgPool2dFuncOptions(2)));
  const torch::Tensor s4 = PrecisionConv(head3, f4);
  return torch::cat({s1, s2, s4}, 1).to(x.scalar_type());
}

}  // namespace rayfusion
