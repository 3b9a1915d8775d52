#include "models/kernels/attention.h"

#include <gtest/gtest.h>

#include "core/error.h"
#include "models/ray_attention.h"
#include "support/attention_reference_test_util.h"
#include "support/kernel_paths_test_util.h"

namespace rayfusion {
namespace kernels {
namespace {

using test::AllPaths;
using test::MaxDiff;
using test::Near;
using torch::indexing::Slice;

struct Shape {
  int64_t B, Dq, Dk, P, C, heads;
};

// Every shape class the kernels special-case: the vector kernel's D = 8 / 16 / 32 with 8 channels per head
// (P = 37, 20, 17: partial ray blocks), and shapes only the scalar kernel takes (Dq != Dk, other head widths).
const Shape kShapes[] = {{2, 16, 16, 37, 32, 4}, {1, 8, 8, 20, 16, 2}, {1, 32, 32, 17, 8, 1},
                         {2, 5, 7, 23, 12, 2},   {1, 16, 16, 19, 48, 3}};

std::string Describe(const Shape& s, bool masked) {
  return "Dq " + std::to_string(s.Dq) + " Dk " + std::to_string(s.Dk) + " C " + std::to_string(s.C) +
         (masked ? " masked" : "");
}

// Forward and the gradients of q, k and v on the three paths, with and without a key mask (one ray with
// every key masked: uniform weights, no score gradient), against each other and the test's own reference.
TEST(AttentionKernels, AllPathsAgreeForwardAndBackward) {
  for (const Shape& s : kShapes) {
    torch::manual_seed(s.Dq * 100 + s.C);
    const torch::Tensor q = torch::randn({s.B, s.Dq, s.P, s.C}) * 2.0, k = torch::randn({s.B, s.Dk, s.P, s.C}),
                        v = torch::randn({s.B, s.Dk, s.P, s.C}), up = torch::randn({s.B, s.Dq, s.P, s.C});
    torch::Tensor mask = torch::rand({s.B, s.Dk, s.P}) > 0.3;
    mask.index_put_({0, Slice(), 3}, false);
    for (const torch::Tensor& m : {torch::Tensor(), mask}) {
      auto core = [&](const std::vector<torch::Tensor>& x) { return RayAttentionCore(x[0], x[1], x[2], m, s.heads, 0.4); };
      std::vector<test::OutAndGrads> runs;
      for (KernelPath path : AllPaths()) runs.push_back(test::RunWithGrads(path, core, {q, k, v}, up));
      test::ExpectPathsAgree(runs, 1e-5, 1e-4, Describe(s, m.defined()));
      EXPECT_TRUE(Near(runs[0].out, ReferenceCore(q, k, v, m, s.heads, 0.4), 1e-5)) << Describe(s, m.defined());
      EXPECT_GT(runs[2].grads[0].abs().max().item<double>(), 1e-3);  // the comparison is not of zeros
      // Without gradients (the inference kernels): the same outputs.
      for (KernelPath path : AllPaths()) {
        const torch::Tensor out = test::RunNoGrad(path, [&] { return RayAttentionCore(q, k, v, m, s.heads, 0.4); });
        EXPECT_TRUE(Near(out, runs[2].out, 1e-5)) << KernelPathName(path) << " " << Describe(s, m.defined());
      }
    }
  }
}

// Strided q (as TokenLinear's views can be) and a strided upstream gradient.
TEST(AttentionKernels, StridedInputsGiveTheSameResults) {
  torch::manual_seed(9);
  const torch::Tensor q = torch::randn({1, 20, 16, 32}).transpose(1, 2), k = torch::randn({1, 16, 20, 32}),
                      v = torch::randn({1, 16, 20, 32}), up = torch::randn({1, 32, 20, 16}).permute({0, 3, 2, 1});
  auto core = [&](const std::vector<torch::Tensor>& x) { return RayAttentionCore(x[0], x[1], x[2], {}, 4, 0.35); };
  std::vector<test::OutAndGrads> runs;
  for (KernelPath path : AllPaths()) runs.push_back(test::RunWithGrads(path, core, {q, k, v}, up));
  test::ExpectPathsAgree(runs, 1e-5, 1e-4, "strided");
}

// bf16 inference: the kernels read bf16 tokens as they are and write bf16, computing in float (the scalar
// path on float copies). On the same bf16 values they give the float result rounded once to bf16; the torch
// ops, which round every intermediate to bf16 too, within a few bf16 steps.
TEST(AttentionKernels, Bf16InferenceOnAllPaths) {
  torch::manual_seed(12);
  for (const int64_t D : {16, 5}) {
    const int64_t B = 2, P = 37, C = 32, heads = 4;
    const torch::Tensor q = (torch::randn({B, D, P, C}) * 2.0).to(torch::kBFloat16),
                        k = torch::randn({B, D, P, C}).to(torch::kBFloat16), v = torch::randn({B, D, P, C}).to(torch::kBFloat16);
    const torch::Tensor mask = torch::rand({B, D, P}) > 0.4;
    for (const torch::Tensor& m : {torch::Tensor(), mask}) {
      const torch::Tensor expected =
          ReferenceCore(q.to(torch::kFloat32), k.to(torch::kFloat32), v.to(torch::kFloat32), m, heads, 0.35);
      for (KernelPath path : AllPaths()) {
        const torch::Tensor got = test::RunNoGrad(path, [&] { return RayAttentionCore(q, k, v, m, heads, 0.35); });
        ASSERT_EQ(got.scalar_type(), torch::kBFloat16) << KernelPathName(path);
        const double rounding = path == KernelPath::kTorchOps ? 1.0 / 32 : 1.0 / 256;
        const torch::Tensor err = (got.to(torch::kFloat32) - expected).abs();
        EXPECT_TRUE((err <= expected.abs() * rounding + 1e-5 + (path == KernelPath::kTorchOps ? 6e-2 : 0.0)).all().item<bool>())
            << KernelPathName(path) << " D = " << D << ": max error " << err.max().item<float>();
      }
    }
    torch::NoGradGuard no_grad;
    EXPECT_THROW(RayAttentionCore(q, k.to(torch::kFloat32), v, mask, heads, 0.35), Error);  // types differ
  }
}

// Finite differences of a scalar of the output (in double, from the float kernels: central differences
// with a step large enough for float rounding), independent of the torch ops, on both kernel paths.
TEST(AttentionKernels, GradientMatchesFiniteDifferences) {
  torch::manual_seed(3);
  const torch::Tensor q = torch::randn({1, 16, 4, 16}), k = torch::randn({1, 16, 4, 16}),
                      v = torch::randn({1, 16, 4, 16}), up = torch::randn({1, 16, 4, 16});
  const torch::Tensor mask = torch::rand({1, 16, 4}) > 0.25;
  for (KernelPath path : {KernelPath::kVector, KernelPath::kScalar}) {
    auto core = [&](const std::vector<torch::Tensor>& x) { return RayAttentionCore(x[0], x[1], x[2], mask, 2, 0.5); };
    const test::OutAndGrads got = test::RunWithGrads(path, core, {q, k, v}, up);
    auto objective = [&](const torch::Tensor& qq, const torch::Tensor& kk, const torch::Tensor& vv) {
      const torch::Tensor out = test::RunNoGrad(path, [&] { return RayAttentionCore(qq, kk, vv, mask, 2, 0.5); });
      return (out.to(torch::kFloat64) * up.to(torch::kFloat64)).sum().item<double>();
    };
    const double eps = 1e-2;
    for (int input = 0; input < 3; ++input) {
      for (int64_t flat : {0L, 37L, 129L, 511L, 1000L}) {
        torch::Tensor x[3] = {q.clone(), k.clone(), v.clone()};
        x[input].view(-1)[flat] += eps;
        const double plus = objective(x[0], x[1], x[2]);
        x[input].view(-1)[flat] -= 2 * eps;
        const double minus = objective(x[0], x[1], x[2]);
        const double numeric = (plus - minus) / (2 * eps), a = got.grads[input].view(-1)[flat].item<double>();
        EXPECT_NEAR(a, numeric, 2e-3 + 2e-2 * std::abs(numeric))
            << KernelPathName(path) << " input " << input << " element " << flat;
      }
    }
  }
}

// The module on every path, with and without gradients: the same output and parameter gradients; with
// system.cpu_training_kernels off, training runs the torch ops.
TEST(AttentionKernels, ModuleAgreesOnEveryPath) {
  torch::manual_seed(4);
  RayAttention attention(32, 4, 0.0);
  const torch::Tensor x = torch::randn({1, 16, 50, 32}), y = torch::randn({1, 16, 50, 32});
  const torch::Tensor mask = torch::rand({1, 16, 50}) > 0.2;
  auto parameter_grads = [&](KernelPath path, bool training_kernels) {
    testing::ForceKernelPath force(path);
    CpuTrainingKernelsGuard enabled(training_kernels);
    attention->zero_grad();
    const torch::Tensor out = attention->forward(x, y, y, mask);
    out.pow(2).sum().backward();
    std::vector<torch::Tensor> result = {out.detach()};
    for (const auto& p : attention->parameters()) result.push_back(p.grad().clone());
    return result;
  };
  const auto reference = parameter_grads(KernelPath::kTorchOps, true);
  for (KernelPath path : {KernelPath::kVector, KernelPath::kScalar}) {
    for (bool training_kernels : {true, false}) {
      const auto got = parameter_grads(path, training_kernels);
      for (size_t i = 0; i < got.size(); ++i)
        EXPECT_LT(MaxDiff(got[i], reference[i]), 1e-3 * (1.0 + reference[i].abs().max().item<double>()))
            << KernelPathName(path) << " " << training_kernels << " " << i;
    }
    const torch::Tensor no_grad = test::RunNoGrad(path, [&] { return attention->forward(x, y, y, mask); });
    EXPECT_LT(MaxDiff(no_grad, reference[0]), 1e-5) << KernelPathName(path);
  }
  EXPECT_TRUE(CpuTrainingKernelsEnabled());
}

// Dispatch: float64 (no kernel) and dropout run the torch ops; bad shapes are refused by the kernels.
TEST(AttentionKernels, DispatchAndBadShapes) {
  torch::manual_seed(5);
  const torch::Tensor q = torch::randn({1, 16, 4, 16}), k = torch::randn({1, 16, 4, 16});
  {
    torch::NoGradGuard no_grad;
    EXPECT_TRUE(Near(RayAttentionCore(q.to(torch::kFloat64), k.to(torch::kFloat64), k.to(torch::kFloat64), {}, 2, 0.5),
                     RayAttentionCore(q, k, k, {}, 2, 0.5), 1e-5));
    EXPECT_THROW(RayAttentionCore(q, k, k.narrow(1, 0, 5), {}, 2, 0.5), Error);
    EXPECT_THROW(RayAttentionCore(q, k, k, {}, 3, 0.5), Error);
    EXPECT_THROW(RayAttentionCore(q, k, k, torch::ones({1, 16, 3}, torch::kBool), 2, 0.5), Error);
  }
  const torch::Tensor qg = q.clone().requires_grad_();
  EXPECT_THROW(RayAttentionCore(qg, k, k.narrow(1, 0, 5), {}, 2, 0.5), Error);
  // Dropout (training only) runs the torch ops: weights dropped at random, so two calls differ.
  EXPECT_GT(MaxDiff(RayAttentionCore(qg, k, k, {}, 2, 0.5, 0.5), RayAttentionCore(qg, k, k, {}, 2, 0.5, 0.5)), 1e-3);
}

}  // namespace
}  // namespace kernels
}  // namespace rayfusion
