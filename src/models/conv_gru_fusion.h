// The ConvGRU fusion baseline of the paper's ablation (NeuralRecon style): a 3D ConvGRU whose hidden
// state is the previous fused volume aligned into the current frame (zeros where the alignment is
// invalid, and for the first frame) and whose input is the current cost volume:
//   z = sigmoid(Wz [h, x]), r = sigmoid(Wr [h, x]), q = tanh(Wq [r h, x]), h' = (1 - z) h + z q.
// Kernels (1, 3, 3) + biases: NeuralRecon's 3x3x3 sparse convs would triple the parameters beyond the
// paper's 0.06 M for this variant.
#pragma once

#include <torch/torch.h>

namespace rayfusion {

class ConvGruFusionImpl : public torch::nn::Module {
 public:
  explicit ConvGruFusionImpl(int64_t channels);
  // current: B x C x D x h x w; hidden: same shape or undefined (zeros). Returns the new hidden state V'_t.
  torch::Tensor forward(const torch::Tensor& current, const torch::Tensor& hidden = {});

 private:
  torch::nn::Conv3d convz{nullptr};
  torch::nn::Conv3d convr{nullptr};
  torch::nn::Conv3d convq{nullptr};
};
TORCH_MODULE(ConvGruFusion);

}  // namespace rayfusion
