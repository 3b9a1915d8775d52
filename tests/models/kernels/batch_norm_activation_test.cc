#include "models/kernels/batch_norm_activation.h"

#include <gtest/gtest.h>

#include "core/error.h"
#include "models/batch_norm.h"
#include "support/kernel_paths_test_util.h"

namespace rayfusion {
namespace kernels {
namespace {

using test::AllPaths;
using test::Near;

struct Case {
  std::vector<int64_t> sizes;
  bool channels_last;
};

// The output, the gradients of input, weight and bias, the running statistics and num_batches_tracked of a
// training step of a fresh batch norm on `path`.
std::vector<torch::Tensor> TrainingStep(KernelPath path, const Case& c, NormActivation act, const torch::Tensor& x0,
                                        const torch::Tensor& upstream) {
  testing::ForceKernelPath force(path);
  torch::manual_seed(12);
  SyncBatchNorm2d bn(c.sizes[1]);
  {
    torch::NoGradGuard no_grad;
    bn->weight.copy_(torch::rand({c.sizes[1]}) + 0.5);
    bn->bias.copy_(torch::randn({c.sizes[1]}));
  }
  bn->train();
  const torch::Tensor x = x0.clone().requires_grad_();
  const torch::Tensor y = BatchNormActivation(x, *bn, act);
  (y * upstream).sum().backward();
  return {y.detach(), x.grad(), bn->weight.grad(), bn->bias.grad(), bn->running_mean.clone(), bn->running_var.clone(),
          bn->num_batches_tracked.clone().to(torch::kFloat)};
}

// The training BatchNorm + activation on the three paths (the torch ops: torch's batch_norm and the in-place
// activation): output, running statistics, num_batches_tracked and the gradients of input, weight and bias,
// for odd and vector-wide channel counts, batches of one and more, and a non-channels-last input (which
// every path runs as the torch ops).
TEST(BatchNormActivationKernels, AllPathsAgreeForwardAndBackward) {
  torch::manual_seed(11);
  const std::vector<Case> cases = {{{2, 5, 7, 9}, true}, {{1, 32, 16, 300}, true}, {{3, 16, 4, 4}, true},
                                   {{2, 6, 5, 5}, false}};
  const char* names[] = {"y", "grad x", "grad weight", "grad bias", "running_mean", "running_var", "batches"};
  for (const Case& c : cases) {
    for (NormActivation act : {NormActivation::kElu, NormActivation::kRelu}) {
      // An offset mean: the kernels' shifted sums must not cancel.
      const torch::Tensor x0 = (torch::randn(c.sizes) * 2 + 3)
                                   .contiguous(c.channels_last ? at::MemoryFormat::ChannelsLast : at::MemoryFormat::Contiguous);
      const torch::Tensor upstream = torch::randn(c.sizes);
      std::vector<std::vector<torch::Tensor>> runs;
      for (KernelPath path : AllPaths()) runs.push_back(TrainingStep(path, c, act, x0, upstream));
      for (size_t p = 0; p < 2; ++p) {
        SCOPED_TRACE(::testing::Message() << c10::IntArrayRef(c.sizes) << (act == NormActivation::kElu ? " elu " : " relu ")
                                          << KernelPathName(AllPaths()[p]));
        if (c.channels_last) {
          EXPECT_TRUE(runs[p][0].is_contiguous(at::MemoryFormat::ChannelsLast));
        }
        for (size_t i = 0; i < runs[p].size(); ++i) {
          EXPECT_TRUE(Near(runs[p][i], runs[2][i], 2e-5)) << names[i] << " against the torch ops";
          EXPECT_TRUE(Near(runs[p][i], runs[1 - p][i], 2e-5)) << names[i] << " against the other kernel path";
        }
      }
      EXPECT_GT(runs[2][1].abs().max().item<double>(), 1e-3);
    }
  }
}

// Without gradients, in eval mode or with a negative momentum (a cumulative average) the torch ops run; a
// batch of one value per channel is refused as torch's.
TEST(BatchNormActivationKernels, DispatchFallsBackToTheTorchOps) {
  torch::manual_seed(13);
  SyncBatchNorm2d bn(4);
  const torch::Tensor x = torch::randn({2, 4, 5, 5}).contiguous(at::MemoryFormat::ChannelsLast);
  {
    torch::NoGradGuard no_grad;
    bn->train();
    const torch::Tensor batch = BatchNormActivation(x, *bn, NormActivation::kRelu);
    EXPECT_TRUE(Near(batch, torch::relu(torch::batch_norm(x, bn->weight, bn->bias, {}, {}, true, 0.0, bn->eps, false)), 1e-5));
    bn->eval();
    const torch::Tensor running = BatchNormActivation(x, *bn, NormActivation::kRelu);
    EXPECT_TRUE(Near(running, torch::relu(torch::batch_norm(x, bn->weight, bn->bias, bn->running_mean, bn->running_var,
                                                            false, 0.0, bn->eps, false)),
                     1e-5));
  }
  bn->train();
  bn->momentum = -1.0;
  const torch::Tensor xg = x.clone().requires_grad_();
  const torch::Tensor y = BatchNormActivation(xg, *bn, NormActivation::kElu);
  EXPECT_TRUE(Near(y.detach(), torch::elu(torch::batch_norm(x, bn->weight, bn->bias, {}, {}, true, 0.0, bn->eps, false)), 1e-5));
  EXPECT_ANY_THROW(BatchNormActivation(torch::randn({1, 3, 1, 1}).requires_grad_(), *bn, NormActivation::kElu));
}

}  // namespace
}  // namespace kernels
}  // namespace rayfusion
