#include "models/op_profile.h"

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
