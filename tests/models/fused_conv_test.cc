#include "models/fused_conv.h"

#include <gtest/gtest.h>

#include "core/error.h"
#include "core/system_info.h"
#include "models/compute_precision.h"

namespace rayfusion {
namespace {

namespace F = torch::nn::functional;

#define SKIP_WITHOUT_ONEDNN() \
  if (!FusedConvAvailable()) GTEST_SKIP() << "built without oneDNN's headers (libdnnl-dev): no fused conv to test"

struct ConvCase {
  std::vector<int64_t> x, weight;
  F::Conv2dFuncOptions options;
  const char* what;
};

// The shape classes the model runs: 3x3 over a plane batch, the depth-axis 3x1 and 1x1 on the ray view,
// a strided conv, a dilated one, and a channel count that is no multiple of oneDNN's 16-lane blocks.
std::vector<ConvCase> Cases() {
  return {{{4, 16, 9, 12}, {24, 16, 3, 3}, F::Conv2dFuncOptions().padding(1), "3x3"},
          {{1, 16, 8, 40}, {16, 16, 3, 1}, F::Conv2dFuncOptions().padding({1, 0}), "3x1 along the planes"},
          {{1, 32, 4, 50}, {64, 32, 1, 1}, F::Conv2dFuncOptions(), "1x1"},
          {{2, 6, 15, 17}, {20, 6, 3, 3}, F::Conv2dFuncOptions().stride(2).padding(1), "strided, 6 channels in"},
          {{1, 8, 13, 13}, {8, 8, 3, 3}, F::Conv2dFuncOptions().padding(2).dilation(2), "dilated"}};
}

float MaxAbs(const torch::Tensor& t) { return t.abs().max().item<float>(); }

// conv + bias [+ accumulate] + ELU / ReLU / nothing in one oneDNN primitive gives F::conv2d's numbers.
TEST(FusedConv2d, MatchesConvThenActivationInFp32) {
  SKIP_WITHOUT_ONEDNN();
  torch::manual_seed(3);
  torch::InferenceMode inference;
  for (const ConvCase& c : Cases()) {
    const torch::Tensor x = torch::randn(c.x).contiguous(at::MemoryFormat::ChannelsLast);
    const torch::Tensor weight = torch::randn(c.weight) * 0.2;
    const torch::Tensor bias = torch::randn({c.weight[0]});
    for (ConvActivation act : {ConvActivation::kNone, ConvActivation::kElu, ConvActivation::kRelu}) {
      for (bool with_bias : {false, true}) {
        F::Conv2dFuncOptions options = c.options;
        if (with_bias) options.bias(bias);
        const torch::Tensor expected = UnfusedConv2d(x, weight, options, act);
        ASSERT_TRUE(FusedConv2dApplies(x, weight, options)) << c.what;
        const torch::Tensor y = FusedConv2dCpu(x, weight, options, act);
        ASSERT_EQ(y.sizes(), expected.sizes()) << c.what;
        EXPECT_LT(MaxAbs(y - expected), 1e-4 * (1.0f + MaxAbs(expected))) << c.what << ", activation " << int(act);
        // Accumulating into an existing output (overwritten with the result).
        torch::Tensor sum = torch::randn(expected.sizes()).contiguous(at::MemoryFormat::ChannelsLast);
        const torch::Tensor expected_sum = UnfusedConv2d(x, weight, options, act, sum);
        const torch::Tensor y_sum = FusedConv2dCpu(x, weight, options, act, sum);
        EXPECT_TRUE(y_sum.is_same(sum));
        EXPECT_LT(MaxAbs(sum - expected_sum), 1e-4 * (1.0f + MaxAbs(expected_sum))) << c.what;
      }
    }
  }
}

// In bf16 (inputs and weights bf16, fp32 accumulation and bias inside oneDNN): the fp32 result on the same
// rounded operands, to bf16's 8-bit mantissa.
TEST(FusedConv2d, MatchesConvThenActivationInBf16) {
  SKIP_WITHOUT_ONEDNN();
  if (GetSystemInfo().bf16 == "no") GTEST_SKIP() << "no AVX-512 on this CPU: oneDNN runs no bf16 conv";
  torch::manual_seed(4);
  torch::InferenceMode inference;
  for (const ConvCase& c : Cases()) {
    const torch::Tensor x = torch::randn(c.x).to(torch::kBFloat16).contiguous(at::MemoryFormat::ChannelsLast);
    const torch::Tensor weight = (torch::randn(c.weight) * 0.2).to(torch::kBFloat16);
    F::Conv2dFuncOptions options = c.options;
    options.bias(torch::randn({c.weight[0]}));
    const torch::Tensor expected = UnfusedConv2d(x.to(torch::kFloat32), weight.to(torch::kFloat32), options,
                                                 ConvActivation::kElu);
    const torch::Tensor y = FusedConv2dCpu(x, weight, options, ConvActivation::kElu);
    ASSERT_EQ(y.scalar_type(), torch::kBFloat16);
    EXPECT_LT(MaxAbs(y.to(torch::kFloat32) - expected), 1e-2 * (1.0f + MaxAbs(expected))) << c.what;
  }
}

// oneDNN's optimised kernels, not its reference code, for every layout the model hands over; in particular a
// dense input narrowed from a larger tensor (a size-1 batch keeps the larger stride), which oneDNN took for
// a strided layout and ran ~100x slower on its reference implementation.
TEST(FusedConv2d, RunsAnOptimisedKernelForNarrowedAndPlainInputs) {
  SKIP_WITHOUT_ONEDNN();
  torch::InferenceMode inference;
  const torch::Tensor tokens = torch::randn({1, 16, 50, 32});  // B x D x P x C
  const torch::Tensor narrowed = tokens.narrow(1, 0, 4).contiguous().permute({0, 3, 1, 2});  // B x C x 4 x P
  ASSERT_NE(narrowed.stride(0), 4 * 50 * 32);  // the case itself: a size-1 dimension's stride of the larger tensor
  const torch::Tensor weight = torch::randn({64, 32, 1, 1});
  const F::Conv2dFuncOptions options = F::Conv2dFuncOptions().bias(torch::randn({64}));
  const std::string impl = FusedConv2dImplementation(narrowed, weight, options, ConvActivation::kElu);
  EXPECT_NE(impl.rfind("ref", 0), 0u) << impl;
  EXPECT_LT(MaxAbs(FusedConv2dCpu(narrowed, weight, options, ConvActivation::kElu) -
                   UnfusedConv2d(narrowed, weight, options, ConvActivation::kElu)),
            1e-4);
  // A plain (NCHW) input is made channels-last first: the same numbers.
  const torch::Tensor plain = torch::randn({2, 16, 9, 12});
  const torch::Tensor w3 = torch::randn({16, 16, 3, 3}) * 0.2;
  const F::Conv2dFuncOptions pad = F::Conv2dFuncOptions().padding(1);
  EXPECT_NE(FusedConv2dImplementation(plain, w3, pad, ConvActivation::kRelu).rfind("ref", 0), 0u);
  EXPECT_LT(MaxAbs(FusedConv2dCpu(plain, w3, pad, ConvActivation::kRelu) - UnfusedConv2d(plain, w3, pad, ConvActivation::kRelu)),
            1e-4);
}

// Where the fused conv does not apply the model keeps the ops: with gradients, grouped, padding by name,
// an input and weight of different types; and a wrong accumulated output is an error that says so.
TEST(FusedConv2d, AppliesOnlyToInferenceConvsItCanRunAndRejectsAWrongOutput) {
  SKIP_WITHOUT_ONEDNN();
  const torch::Tensor x = torch::randn({1, 8, 6, 6});
  const torch::Tensor weight = torch::randn({8, 8, 3, 3});
  const F::Conv2dFuncOptions pad = F::Conv2dFuncOptions().padding(1);
  EXPECT_FALSE(FusedConv2dApplies(x, weight, pad));  // gradients on (GradMode)
  torch::InferenceMode inference;
  EXPECT_TRUE(FusedConv2dApplies(x, weight, pad));
  EXPECT_FALSE(FusedConv2dApplies(x, torch::randn({8, 4, 3, 3}), F::Conv2dFuncOptions(pad).groups(2)));
  EXPECT_FALSE(FusedConv2dApplies(x, weight, F::Conv2dFuncOptions().padding(torch::kSame)));
  EXPECT_FALSE(FusedConv2dApplies(x, weight.to(torch::kBFloat16), pad));
  EXPECT_FALSE(FusedConv2dApplies(x.to(torch::kFloat64), weight.to(torch::kFloat64), pad));
  try {
    FusedConv2dCpu(x, weight, pad, ConvActivation::kElu, torch::zeros({1, 8, 5, 5}));
    FAIL() << "no error for an accumulated output of the wrong shape";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("accumulated output"), std::string::npos) << e.what();
  }
}

// The model's entry point: PrecisionConv2dActivation fuses at inference and gives the same numbers as the
// separate ops it runs with gradients on (which also backpropagate).
TEST(FusedConv2d, PrecisionConv2dActivationSameWithAndWithoutGradients) {
  torch::manual_seed(5);
  const torch::Tensor x = torch::randn({3, 16, 10, 11}).contiguous(at::MemoryFormat::ChannelsLast);
  const torch::Tensor weight = (torch::randn({16, 16, 3, 3}) * 0.2).requires_grad_();
  const F::Conv2dFuncOptions options = F::Conv2dFuncOptions().padding(1).bias(torch::randn({16}));
  const torch::Tensor accumulate = torch::randn({3, 16, 10, 11}).contiguous(at::MemoryFormat::ChannelsLast);
  const torch::Tensor trained = PrecisionConv2dActivation(x, weight, options, ConvActivation::kElu, accumulate);
  trained.sum().backward();
  ASSERT_TRUE(weight.grad().defined());
  torch::Tensor inferred;
  {
    torch::InferenceMode inference;
    inferred = PrecisionConv2dActivation(x, weight.detach(), options, ConvActivation::kElu, accumulate.clone());
  }
  EXPECT_LT(MaxAbs(inferred - trained.detach()), 1e-4);
}

}  // namespace
}  // namespace rayfusion
