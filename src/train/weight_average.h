// An exponential moving average of the trained weights (Polyak averaging), kept beside the model during
// training and saved in every checkpoint as its "averaged" weights.
//
// Why: on a real recording, checkpoints of one run a few hundred steps apart differ by 1-2 mm MAE (as much
// as fusion gains), because AdamW's last steps move the weights along the noise of single-clip batches.
// Averaging the weights of the last ~1/(1-decay) steps removes most of that noise at no training cost
// (docs/history/real-data-ablations.md: the averaged against the trained weights of the same run).
//
//   averaged <- d * averaged + (1 - d) * trained,   d = min(decay, (1 + step) / (10 + step))
//
// The ramp of d keeps the first steps from being dominated by the random initial weights. Floating-point
// buffers (BatchNorm running statistics) are averaged the same way; integer buffers are copied.
#pragma once

#include <torch/torch.h>

#include <memory>

namespace rayfusion {

class WeightAverage {
 public:
  // `averaged` is a second instance of the trained model's architecture (same parameter and buffer names
  // and shapes); it starts as a copy of `trained`. `decay` in (0, 1).
  WeightAverage(std::shared_ptr<torch::nn::Module> averaged, const torch::nn::Module& trained, double decay);

  // After an optimiser step: moves the averaged weights towards `trained`. `step` = optimiser steps done.
  void Update(const torch::nn::Module& trained, int64_t step);
  // The averaging factor Update uses at `step`.
  double DecayAt(int64_t step) const;
  // Makes the average a copy of `trained` (a resumed run whose checkpoint holds no averaged weights).
  void CopyFrom(const torch::nn::Module& trained);

  torch::nn::Module& averaged() { return *averaged_; }
  const torch::nn::Module& averaged() const { return *averaged_; }
  double decay() const { return decay_; }

 private:
  std::shared_ptr<torch::nn::Module> averaged_;
  double decay_;
};

}  // namespace rayfusion
