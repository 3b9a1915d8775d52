#include "train/lr_schedule.h"

#include <algorithm>
#include <cmath>

#include "core/error.h"

namespace rayfusion {

MultiStepLR::MultiStepLR(double base_lr, std::vector<int64_t> milestones_epochs, double gamma)
    : base_lr_(base_lr), milestones_(std::move(milestones_epochs)), gamma_(gamma) {
  std::sort(milestones_.begin(), milestones_.end());
}

double MultiStepLR::LearningRateAt(int64_t epoch) const {
  const auto passed = std::upper_bound(milestones_.begin(), milestones_.end(), epoch) - milestones_.begin();
  return base_lr_ * std::pow(gamma_, static_cast<double>(passed));
}

double MultiStepLR::Apply(torch::optim::Optimizer& optimizer, int64_t epoch) const {
  const double lr = LearningRateAt(epoch);
  for (auto& group : optimizer.param_groups()) {
    auto& options = group.options();
    if (auto* o = dynamic_cast<torch::optim::AdamWOptions*>(&options)) o->lr(lr);
    else if (auto* a = dynamic_cast<torch::optim::AdamOptions*>(&options)) a->lr(lr);
    else if (auto* s = dynamic_cast<torch::optim::SGDOptions*>(&options)) s->lr(lr);
    else Fail("MultiStepLR: unsupported optimiser options");
  }
  return lr;
}

}  // namespace rayfusion
