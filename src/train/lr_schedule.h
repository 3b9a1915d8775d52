// MultiStepLR as in PyTorch: lr = base_lr * gamma^(number of milestones <= epoch). Stateless on purpose:
// the rate is recomputed from the epoch, so a resumed run gets exactly the rate of an uninterrupted
// one (torch::load of an optimiser does not restore its lr; see engineering notes).
#pragma once

#include <torch/torch.h>

#include <vector>

namespace rayfusion {

class MultiStepLR {
 public:
  MultiStepLR(double base_lr, std::vector<int64_t> milestones_epochs, double gamma);
  double LearningRateAt(int64_t epoch) const;
  // Sets the rate of every parameter group of an Adam/AdamW/SGD optimiser for `epoch`; returns it.
  double Apply(torch::optim::Optimizer& optimizer, int64_t epoch) const;

 private:
  double base_lr_;
  std::vector<int64_t> milestones_;
  double gamma_;
};

}  // namespace rayfusion
