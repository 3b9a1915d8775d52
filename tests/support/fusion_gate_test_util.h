// The gated cross-attention (model.fusion.gated) starts closed: an untrained model's fused frames equal its
// single-view ones, and no gradient reaches what is behind the gate. Tests about what the state changes
// open it to the size a few optimiser steps give it.
#pragma once

#include <torch/torch.h>

#include <string>

namespace rayfusion::testing {

// Sets every parameter named ...cross_gate to `value`; returns how many it set.
inline int OpenFusionGates(torch::nn::Module& model, double value = 0.1) {
  torch::NoGradGuard no_grad;
  int opened = 0;
  const std::string suffix = "cross_gate";
  for (auto& item : model.named_parameters()) {
    const std::string& key = item.key();
    if (key.size() >= suffix.size() && key.compare(key.size() - suffix.size(), suffix.size(), suffix) == 0) {
      item.value().fill_(value);
      ++opened;
    }
  }
  return opened;
}

}  // namespace rayfusion::testing
