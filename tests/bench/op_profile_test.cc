#include "bench/op_profile.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "core/error.h"

namespace rayfusion {
namespace {

TEST(OpProfile, CountsConvolutionAndMatmulFlopsOfTheOpsRun) {
  torch::InferenceMode guard;
  const torch::Tensor x = torch::randn({2, 3, 10, 12}), w = torch::randn({5, 3, 3, 3});
  const torch::Tensor a = torch::randn({7, 11}), b = torch::randn({11, 13});
  OpProfile profile;
  (void)torch::conv2d(x, w, {}, 1, 1);        // 2 x 5 x 10 x 12 outputs, 3 x 3 x 3 multiply-adds each
  (void)torch::mm(a, b);                      // 7 x 13 outputs, 11 each
  (void)torch::relu(x);                       // element-wise: timed, not counted
  profile.Stop();
  (void)torch::mm(a, b);                      // after Stop: not recorded
  const auto& ops = profile.ops();
  ASSERT_TRUE(ops.count("aten::convolution"));
  EXPECT_DOUBLE_EQ(ops.at("aten::convolution").flops, 2.0 * 2 * 5 * 10 * 12 * 27);
  EXPECT_EQ(ops.at("aten::mm").calls, 1);
  EXPECT_DOUBLE_EQ(ops.at("aten::mm").flops, 2.0 * 7 * 13 * 11);
  EXPECT_EQ(ops.at("aten::relu").flops, 0.0);
  EXPECT_DOUBLE_EQ(profile.TotalFlops(), 2.0 * 2 * 5 * 10 * 12 * 27 + 2.0 * 7 * 13 * 11);
  EXPECT_GT(profile.TotalSelfMs(), 0.0);
}

TEST(OpProfile, SlowestCallsNameTheOpItsCallerAndInputSizes) {
  torch::InferenceMode guard;
  const torch::Tensor small = torch::randn({4, 4}), large = torch::randn({256, 256, 64});
  OpProfile profile;
  (void)small.transpose(0, 1).contiguous();
  (void)large.transpose(0, 2).contiguous();  // the slowest: a strided copy of 4M floats
  profile.Stop();
  const std::vector<OpCall> calls = profile.SlowestCalls(2);
  ASSERT_EQ(calls.size(), 2u);
  EXPECT_EQ(calls[0].name, "aten::copy_");
  EXPECT_GE(calls[0].self_ms, calls[1].self_ms);
  ASSERT_FALSE(calls[0].input_sizes.empty());
  EXPECT_EQ(calls[0].input_sizes[0], (std::vector<int64_t>{64, 256, 256}));  // copy_(self, src): self first
  EXPECT_FALSE(calls[0].caller.empty());  // inside aten::contiguous / aten::clone
  EXPECT_GE(profile.SlowestCalls(1000).size(), 4u);  // every call is kept: contiguous, its clone, copy_ ... twice
}

TEST(OpProfile, CountedFlopsFormulas) {
  EXPECT_DOUBLE_EQ(CountedFlops("aten::addmm", {{5}, {4, 3}, {3, 5}}, {4, 5}), 2.0 * 4 * 3 * 5);
  EXPECT_DOUBLE_EQ(CountedFlops("aten::bmm", {{6, 4, 3}, {6, 3, 5}}, {6, 4, 5}), 2.0 * 6 * 4 * 3 * 5);
  // Ray attention: q B x Dq x P x C, k B x Dk x P x C.
  EXPECT_DOUBLE_EQ(CountedFlops("rayfusion::ray_attention_core", {{1, 16, 100, 32}, {1, 12, 100, 32}}, {1, 16, 100, 32}),
                   4.0 * 100 * 16 * 12 * 32);
  EXPECT_EQ(CountedFlops("aten::add", {{3}, {3}}, {3}), 0.0);
}

TEST(OpProfile, OnePerThread) {
  OpProfile first;
  EXPECT_THROW(OpProfile second, Error);
}

}  // namespace
}  // namespace rayfusion
