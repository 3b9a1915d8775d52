#include "train/lr_schedule.h"

#include <algorithm>
#include <cmath>

#include "core/config.h"
#include "core/error.h"
#include "core/option_binder.h"

namespace rayfusion {

LrSchedule::LrSchedule(LrScheduleOptions options) : options_(std::move(options)) {
  RAYFUSION_CHECK(options_.kind == "multistep" || options_.kind == "cosine", "train.lr_schedule = '", options_.kind,
                  "': expected multistep or cosine");
  RAYFUSION_CHECK(options_.decay_start >= 0.0 && options_.decay_start < 1.0, "train.lr_decay_start = ",
                  options_.decay_start, ": expected a share of the budget in [0, 1)");
  std::sort(options_.milestones_epochs.begin(), options_.milestones_epochs.end());
}

double LrSchedule::RateAt(const SchedulePoint& at) const {
  double lr = options_.base_lr;
  if (options_.kind == "multistep") {
    const auto& m = options_.milestones_epochs;
    const auto passed = std::upper_bound(m.begin(), m.end(), at.epoch) - m.begin();
    lr *= std::pow(options_.gamma, static_cast<double>(passed));
  } else {
    const double start = options_.decay_start;
    const double p = std::clamp((at.fraction_done - start) / (1.0 - start), 0.0, 1.0);
    lr *= options_.min_factor + (1.0 - options_.min_factor) * 0.5 * (1.0 + std::cos(M_PI * p));
  }
  if (at.step < options_.warmup_steps) lr *= static_cast<double>(at.step + 1) / options_.warmup_steps;
  return lr;
}

double LrSchedule::Apply(torch::optim::Optimizer& optimizer, const SchedulePoint& at) const {
  const double lr = RateAt(at);
  for (auto& group : optimizer.param_groups()) {
    auto& options = group.options();
    if (auto* o = dynamic_cast<torch::optim::AdamWOptions*>(&options)) o->lr(lr);
    else if (auto* a = dynamic_cast<torch::optim::AdamOptions*>(&options)) a->lr(lr);
    else if (auto* s = dynamic_cast<torch::optim::SGDOptions*>(&options)) s->lr(lr);
    else Fail("LrSchedule: unsupported optimiser options");
  }
  return lr;
}

}  // namespace rayfusion
