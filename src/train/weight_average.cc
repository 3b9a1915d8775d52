#include "train/weight_average.h"

#include <algorithm>

#include "core/error.h"

namespace rayfusion {

namespace {

// The parameters and buffers of `a` and `b` side by side, checked to match by name and shape.
std::vector<std::pair<torch::Tensor, torch::Tensor>> Pairs(torch::nn::Module& a, const torch::nn::Module& b) {
  std::vector<std::pair<torch::Tensor, torch::Tensor>> pairs;
  auto add = [&](const torch::OrderedDict<std::string, torch::Tensor>& mine,
                 const torch::OrderedDict<std::string, torch::Tensor>& theirs, const char* what) {
    RAYFUSION_CHECK(mine.size() == theirs.size(), "weight average: the averaged model has ", mine.size(), " ", what,
                    ", the trained one ", theirs.size());
    for (size_t i = 0; i < mine.size(); ++i) {
      RAYFUSION_CHECK(mine[i].key() == theirs[i].key() && mine[i].value().sizes() == theirs[i].value().sizes(),
                      "weight average: ", what, " ", mine[i].key(), " ", mine[i].value().sizes(), " does not match ",
                      theirs[i].key(), " ", theirs[i].value().sizes());
      pairs.emplace_back(mine[i].value(), theirs[i].value());
    }
  };
  add(a.named_parameters(), b.named_parameters(), "parameters");
  add(a.named_buffers(), b.named_buffers(), "buffers");
  return pairs;
}

}  // namespace

WeightAverage::WeightAverage(std::shared_ptr<torch::nn::Module> averaged, const torch::nn::Module& trained, double decay)
    : averaged_(std::move(averaged)), decay_(decay) {
  RAYFUSION_CHECK(averaged_ != nullptr, "weight average: no model to hold the averaged weights");
  RAYFUSION_CHECK(decay > 0.0 && decay < 1.0, "weight average: decay must be in (0, 1), got ", decay);
  // Never trained itself: no autograd history or gradients, and eval() so that BatchNorm uses its statistics.
  for (auto& p : averaged_->parameters()) p.set_requires_grad(false);
  averaged_->eval();
  CopyFrom(trained);
}

double WeightAverage::DecayAt(int64_t step) const {
  return std::min(decay_, (1.0 + static_cast<double>(step)) / (10.0 + static_cast<double>(step)));
}

void WeightAverage::Update(const torch::nn::Module& trained, int64_t step) {
  torch::NoGradGuard no_grad;
  const double d = DecayAt(step);
  for (auto& [mine, theirs] : Pairs(*averaged_, trained)) {
    if (mine.is_floating_point())
      mine.lerp_(theirs.detach(), 1.0 - d);
    else
      mine.copy_(theirs);
  }
}

void WeightAverage::CopyFrom(const torch::nn::Module& trained) {
  torch::NoGradGuard no_grad;
  for (auto& [mine, theirs] : Pairs(*averaged_, trained)) mine.copy_(theirs.detach());
}

}  // namespace rayfusion
