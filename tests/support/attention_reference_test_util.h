// Test helper: the per-ray attention core written with plain torch ops, an independent reference the
// attention op's paths (tests/models/kernels/attention_test.cc) are checked against.
#pragma once

#include <torch/torch.h>

namespace rayfusion {

// softmax(q k^T * scale) v per ray and head on B x D x P x C tokens; mask B x Dk x P (false = masked key,
// score -1e9) or undefined.
inline torch::Tensor ReferenceCore(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v,
                                   const torch::Tensor& mask, int64_t heads, double scale) {
  const int64_t B = q.size(0), Dq = q.size(1), P = q.size(2), C = q.size(3), Dk = k.size(1), dh = C / heads;
  auto split = [&](const torch::Tensor& x, int64_t L) { return x.reshape({B, L, P, heads, dh}).permute({0, 2, 3, 1, 4}); };
  torch::Tensor s = torch::matmul(split(q, Dq), split(k, Dk).transpose(-2, -1)) * scale;
  if (mask.defined()) s = s.masked_fill(mask.logical_not().permute({0, 2, 1}).view({B, P, 1, 1, Dk}), -1e9);
  return torch::matmul(torch::softmax(s, -1), split(v, Dk)).permute({0, 3, 1, 2, 4}).reshape({B, Dq, P, C});
}

}  // namespace rayfusion
