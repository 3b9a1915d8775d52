#include "models/conv_batch_norm.h"

#include <gtest/gtest.h>

#include "core/error.h"

namespace rayfusion {
namespace {

namespace F = torch::nn::functional;

// A batch norm with statistics unlike the defaults, as after training.
SyncBatchNorm2d TrainedBatchNorm(int64_t channels) {
  SyncBatchNorm2d bn(channels);
  torch::NoGradGuard no_grad;
  bn->weight.uniform_(0.5, 1.5);
  bn->bias.uniform_(-0.5, 0.5);
  bn->running_mean.uniform_(-1.0, 1.0);
  bn->running_var.uniform_(0.2, 3.0);
  return bn;
}

TEST(ConvBatchNorm, FoldedAtInferenceMatchesConvThenBatchNorm) {
  torch::manual_seed(8);
  torch::nn::Conv2d conv(torch::nn::Conv2dOptions(5, 7, 3).stride(2).padding(1).bias(false));
  SyncBatchNorm2d bn = TrainedBatchNorm(7);
  bn->eval();
  const torch::Tensor x = torch::randn({2, 5, 11, 13});
  for (const torch::Tensor& input : {x, x.contiguous(at::MemoryFormat::ChannelsLast)}) {
    const torch::Tensor expected = bn->forward(conv->forward(input)).detach();
    torch::Tensor folded;
    {
      torch::InferenceMode guard;  // the folded path
      folded = ConvBatchNorm(input, *conv, *bn);
    }
    ASSERT_EQ(folded.sizes(), expected.sizes());
    EXPECT_LT((folded - expected).abs().max().item<float>(), 1e-5);
    // With gradients on, the ordinary ops (the same numbers up to rounding).
    EXPECT_LT((ConvBatchNorm(input, *conv, *bn).detach() - expected).abs().max().item<float>(), 1e-6);
  }
}

TEST(ConvBatchNorm, TrainingModeUsesBatchStatisticsAndUpdatesRunningOnes) {
  torch::manual_seed(9);
  const torch::Tensor w = torch::randn({4, 3, 3, 3});
  SyncBatchNorm2d bn = TrainedBatchNorm(4);
  bn->train();
  const torch::Tensor before = bn->running_mean.clone();
  const torch::Tensor x = torch::randn({2, 3, 8, 9}) + 2.0;
  torch::Tensor y;
  {
    torch::InferenceMode guard;  // no gradients, but training mode: never folded
    y = ConvBatchNorm(x, w, F::Conv2dFuncOptions().padding({1, 1}), *bn);
  }
  // Batch statistics: every channel of the output has zero mean and unit variance (times gamma, plus beta).
  const torch::Tensor normalised = (y - bn->bias.view({1, -1, 1, 1})) / bn->weight.view({1, -1, 1, 1});
  EXPECT_LT(normalised.mean({0, 2, 3}).abs().max().item<float>(), 1e-4);
  EXPECT_FALSE(bn->running_mean.equal(before));
}

TEST(ConvBatchNorm, RefusesAConvWithABiasOrTheWrongWidth) {
  torch::nn::Conv2d biased(torch::nn::Conv2dOptions(3, 4, 3).padding(1));
  SyncBatchNorm2d bn(4);
  const torch::Tensor x = torch::randn({1, 3, 5, 5});
  EXPECT_THROW(ConvBatchNorm(x, *biased, *bn), Error);
  EXPECT_THROW(ConvBatchNorm(x, torch::randn({5, 3, 3, 3}), F::Conv2dFuncOptions(), *bn), Error);
}

// A residual block's end, act(bn(conv(x)) + residual): folded and fused at inference, the same numbers as
// the ops with gradients on; a residual the caller keeps (may_overwrite = false) is left as it was.
TEST(ConvBatchNorm, AddActivationAtInferenceMatchesTheOpsAndKeepsAResidualItMayNotOverwrite) {
  torch::manual_seed(9);
  torch::nn::Conv2d conv(torch::nn::Conv2dOptions(8, 8, 3).padding(1).bias(false));
  SyncBatchNorm2d bn = TrainedBatchNorm(8);
  bn->eval();
  const torch::Tensor x = torch::randn({2, 8, 9, 10}).contiguous(at::MemoryFormat::ChannelsLast);
  const torch::Tensor residual = torch::randn({2, 8, 9, 10}).contiguous(at::MemoryFormat::ChannelsLast);
  for (NormActivation act : {NormActivation::kRelu, NormActivation::kElu}) {
    torch::Tensor expected = bn->forward(conv->forward(x)) + residual;
    expected = (act == NormActivation::kRelu ? torch::relu(expected) : torch::elu(expected)).detach();
    EXPECT_LT((ConvBatchNormAddActivation(x, *conv, *bn, residual, false, act).detach() - expected).abs().max().item<float>(),
              1e-5);
    torch::InferenceMode guard;
    const torch::Tensor kept = residual.clone();
    const torch::Tensor y = ConvBatchNormAddActivation(x, *conv, *bn, residual, false, act);
    EXPECT_LT((y - expected).abs().max().item<float>(), 1e-4);
    EXPECT_TRUE(torch::equal(residual, kept));
    torch::Tensor scratch = residual.clone();
    EXPECT_LT((ConvBatchNormAddActivation(x, *conv, *bn, scratch, true, act) - expected).abs().max().item<float>(), 1e-4);
  }
}

}  // namespace
}  // namespace rayfusion
