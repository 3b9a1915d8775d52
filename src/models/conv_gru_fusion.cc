#include "models/conv_gru_fusion.h"

#include "core/error.h"
#include "models/compute_precision.h"

namespace rayfusion {

namespace {
torch::nn::Conv3d GateConv(int64_t channels) {
  return torch::nn::Conv3d(torch::nn::Conv3dOptions(2 * channels, channels, {1, 3, 3}).padding({0, 1, 1}));
}
}  // namespace

ConvGruFusionImpl::ConvGruFusionImpl(int64_t channels) {
  convz = register_module("convz", GateConv(channels));
  convr = register_module("convr", GateConv(channels));
  convq = register_module("convq", GateConv(channels));
}

torch::Tensor ConvGruFusionImpl::forward(const torch::Tensor& current, const torch::Tensor& hidden) {
  const torch::Tensor h = hidden.defined() ? hidden : torch::zeros_like(current);
  RAYFUSION_CHECK(h.sizes() == current.sizes(), "ConvGRU fusion: hidden ", h.sizes(), " does not match the input ",
                  current.sizes());
  const torch::Tensor hx = torch::cat({h, current}, 1);
  const torch::Tensor z = torch::sigmoid(PrecisionConv(convz, hx));
  const torch::Tensor r = torch::sigmoid(PrecisionConv(convr, hx));
  const torch::Tensor q = torch::tanh(PrecisionConv(convq, torch::cat({r * h, current}, 1)));
  return (1 - z) * h + z * q;
}

}  // namespace rayfusion
