#include "models/depth_regression.h"

#include "core/error.h"
#include "models/compute_precision.h"
#include "models/cpu_kernels.h"
#include "models/full_resolution_kernels.h"
#include "models/volume_layout.h"

namespace rayfusion {

namespace F = torch::nn::functional;

torch::Tensor ExpectedDepth(const torch::Tensor& probabilities, const torch::Tensor& plane_depths_m) {
  RAYFUSION_CHECK(probabilities.dim() == 4 && probabilities.size(1) == plane_depths_m.numel(),
                  "regression: probabilities must be B x D x H x W with D = ", plane_depths_m.numel(), ", got ",
                  probabilities.sizes());
  return (probabilities * plane_depths_m.view({1, -1, 1, 1})).sum(1, /*keepdim=*/true);
}

torch::Tensor ShufflePlaneLogits(const torch::Tensor& logits) {
  RAYFUSION_CHECK(logits.dim() == 5 && logits.size(1) == 16, "regression: logits must be B x 16 x D x h x w, got ",
                  logits.sizes());
  const int64_t B = logits.size(0), D = logits.size(2), h = logits.size(3), w = logits.size(4);
  // Plane d owns channels 16 d .. 16 d + 15 of the shuffled tensor.
  return torch::pixel_shuffle(logits.transpose(1, 2).reshape({B, D * 16, h, w}), 4);
}

DepthRegressionImpl::DepthRegressionImpl(int64_t channels, const DepthPlanes& planes) : planes_(planes) {
  conv = register_module("conv", torch::nn::Conv3d(torch::nn::Conv3dOptions(channels, 16, 3).padding(1).bias(false)));
}

DepthRegressionImpl::Output DepthRegressionImpl::forward(const torch::Tensor& volume) {
  Output out;
  if (UseCpuVolumeInferenceKernel(volume)) {  // a float32 or (bf16 inference) bf16 volume
    // The 3D conv as one conv2d of the planes (full_resolution_kernels.h): kernel depth j's 16 x C x 3 x 3
    // slice as output channels 16 j .. 16 j + 15.
    const torch::Tensor w = conv->weight;
    const torch::Tensor plane_weight =
        w.permute({2, 0, 1, 3, 4}).reshape({3 * w.size(0), w.size(1), 3, 3}).contiguous(at::MemoryFormat::ChannelsLast);
    // bf16 inference: the taps stay bf16 (the kernel reads them so), one full-resolution cast fewer.
    const torch::Tensor planes = PlaneView(volume);
    const torch::Tensor taps = PrecisionConv2d(InferenceInBf16(planes) ? planes.to(torch::kBFloat16) : planes,
                                               plane_weight, F::Conv2dFuncOptions().padding(1));
    PlaneSoftmax s = PlaneSoftmaxCpu(taps, volume.size(0), planes_.DepthsTensor(volume.options().dtype(torch::kFloat32)));
    out.probabilities = std::move(s.probabilities);
    out.depth_m = std::move(s.depth_m);
    out.max_probability = std::move(s.max_probability);
    return out;
  }
  // NCDHW for the full 3x3x3 conv: LibTorch's Conv3d is fast in that layout (17 ms against 137 ms
  // channels-last at 384x512) and slow on a ChannelsLast3d input.
  out.probabilities = torch::softmax(ShufflePlaneLogits(PrecisionConv(conv, volume.contiguous())), 1);
  out.depth_m = ExpectedDepth(out.probabilities, planes_.DepthsTensor(volume.options()));
  return out;
}

}  // namespace rayfusion
