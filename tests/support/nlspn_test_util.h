// The NLSPN module's output and gradients in one training step, for the tests that compare its paths
// (kernels/nlspn_test.cc: scalar against torch ops; nlspn_test.cc: training kernels against torch ops).
#pragma once

#include <torch/torch.h>

#include <vector>

#include "models/nlspn.h"

namespace rayfusion::testing {

// spn(depth, confidence, rgb, sparse) on the path the caller's scope selects, then the gradients of
// sum(output * upstream): {output, depth grad, confidence grad, then each parameter's in parameters() order}.
inline std::vector<torch::Tensor> NlspnOutputAndGrads(NLSPN& spn, const torch::Tensor& depth,
                                                      const torch::Tensor& confidence, const torch::Tensor& rgb,
                                                      const torch::Tensor& sparse, const torch::Tensor& upstream) {
  spn->zero_grad();
  const torch::Tensor d = depth.clone().requires_grad_(), c = confidence.clone().requires_grad_();
  const torch::Tensor out = spn->forward(d, c, rgb, sparse);
  (out * upstream).sum().backward();
  std::vector<torch::Tensor> result = {out.detach(), d.grad(), c.grad()};
  for (const auto& p : spn->parameters()) result.push_back(p.grad().clone());
  return result;
}

}  // namespace rayfusion::testing
