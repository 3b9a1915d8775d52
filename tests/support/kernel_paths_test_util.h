// Test helpers for the kernel ops (src/models/kernels/): run an op on each KernelPath (vector, scalar,
// torch ops), with its gradients, and compare the paths.
#pragma once

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <string>
#include <vector>

#include "models/kernels/kernel_path.h"

namespace rayfusion {
namespace kernels {
namespace test {

inline const std::vector<KernelPath>& AllPaths() {
  static const std::vector<KernelPath> paths = {KernelPath::kVector, KernelPath::kScalar, KernelPath::kTorchOps};
  return paths;
}

// Sparse depth (2 x 1 x 24 x 20, metres, about 10 % samples, seed 3) for planes 0.5 .. 8 m with samples
// below d_min (at [0][0][0][0]: plane 0), beyond d_max (at [1][0][23][19]: plane 15, residual 0.5) and a
// negative entry (at [1][0][4][5]: no sample).
inline torch::Tensor SparseDepthAroundThePlanes() {
  torch::manual_seed(3);
  torch::Tensor sparse = torch::where(torch::rand({2, 1, 24, 20}) < 0.1, torch::rand({2, 1, 24, 20}) * 10,
                                      torch::zeros({2, 1, 24, 20}));
  sparse[0][0][0][0] = 0.1;
  sparse[1][0][23][19] = 30.0;
  sparse[1][0][4][5] = -2.0;
  return sparse;
}

inline double MaxDiff(const torch::Tensor& a, const torch::Tensor& b) {
  return (a.to(torch::kFloat64) - b.to(torch::kFloat64)).abs().max().item<double>();
}

// |a - b| <= tol (1 + max |b|) everywhere, NaN where b has NaN.
inline ::testing::AssertionResult Near(const torch::Tensor& a, const torch::Tensor& b, double tol) {
  if (a.sizes() != b.sizes())
    return ::testing::AssertionFailure() << "sizes " << a.sizes() << " and " << b.sizes();
  const torch::Tensor a64 = a.to(torch::kFloat64), b64 = b.to(torch::kFloat64);
  if (!torch::equal(a64.isnan(), b64.isnan())) return ::testing::AssertionFailure() << "NaN at other places";
  const double scale = 1.0 + torch::nan_to_num(b64).abs().max().item<double>();
  const double diff = (torch::nan_to_num(a64) - torch::nan_to_num(b64)).abs().max().item<double>();
  if (diff <= tol * scale) return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure() << "max difference " << diff << " > " << tol << " x " << scale;
}

// An op's output and the gradients of sum(output * upstream) for its inputs (undefined where none).
struct OutAndGrads {
  torch::Tensor out;
  std::vector<torch::Tensor> grads;
};

// fn(inputs) on `path`, gradients on; inputs are cloned and made to require a gradient where `needs_grad`
// says so (all of them when it is empty).
template <typename Fn>
OutAndGrads RunWithGrads(KernelPath path, Fn&& fn, const std::vector<torch::Tensor>& inputs,
                         const torch::Tensor& upstream, std::vector<bool> needs_grad = {}) {
  testing::ForceKernelPath force(path);
  std::vector<torch::Tensor> x, differentiable;
  for (size_t i = 0; i < inputs.size(); ++i) {
    x.push_back(inputs[i].detach().clone());
    if (needs_grad.empty() || needs_grad[i]) differentiable.push_back(x.back().requires_grad_());
  }
  OutAndGrads r;
  const torch::Tensor out = fn(x);
  r.out = out.detach();
  const auto grads = torch::autograd::grad({(out.to(torch::kFloat32) * upstream).sum()}, differentiable, {},
                                           /*retain_graph=*/false, /*create_graph=*/false, /*allow_unused=*/true);
  for (const auto& g : grads) r.grads.push_back(g.defined() ? g : torch::zeros({0}));
  return r;
}

// fn() on `path` without gradients.
template <typename Fn>
torch::Tensor RunNoGrad(KernelPath path, Fn&& fn) {
  testing::ForceKernelPath force(path);
  torch::NoGradGuard no_grad;
  return fn();
}

// Every path's output and gradients within `out_tol` / `grad_tol` (relative to 1 + max |reference|) of
// the torch ops' and of each other's; `grad_tols`, where given, per gradient.
inline void ExpectPathsAgree(const std::vector<OutAndGrads>& by_path, double out_tol, double grad_tol,
                             const std::string& what, const std::vector<double>& grad_tols = {}) {
  ASSERT_EQ(by_path.size(), 3u);
  const char* names[] = {"vector", "scalar", "torch ops"};
  for (size_t p = 0; p < 2; ++p) {
    for (size_t q = p + 1; q < 3; ++q) {
      SCOPED_TRACE(what + ": " + names[p] + " against " + names[q]);
      EXPECT_TRUE(Near(by_path[p].out, by_path[q].out, out_tol)) << "output";
      ASSERT_EQ(by_path[p].grads.size(), by_path[q].grads.size());
      for (size_t i = 0; i < by_path[p].grads.size(); ++i)
        EXPECT_TRUE(Near(by_path[p].grads[i], by_path[q].grads[i], i < grad_tols.size() ? grad_tols[i] : grad_tol))
            << "gradient " << i;
    }
  }
}

}  // namespace test
}  // namespace kernels
}  // namespace rayfusion
