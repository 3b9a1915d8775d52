#include "models/kernels/add_layer_norm.h"

#include <ATen/Parallel.h>

#include <cmath>

#include "models/kernels/kernel_path.h"
#include "models/kernels/tensor_access.h"
#include "models/kernels/vec.h"

namespace rayfusion {
namespace kernels {

namespace {

using vec::kLanes;
using vec::LoadVec;
using vec::StoreVec;
using vec::VecF;

// ---- Problem: tokens of C = 16 n channels (n <= 4), float or raw bf16 bits (T) in and out; the residual
// may be null; the affine weight and bias float.
template <typename T>
struct LayerNormProblem {
  const T* x;
  const T* r;
  const float* weight;
  const float* bias;
  float eps;
  int64_t C;
  T* out;
};

// ---- Scalar loop: one channel at a time, the statistics summed in the channels' order.
template <typename T>
RAYFUSION_SCALAR_LOOP void AddLayerNormRowsScalar(const LayerNormProblem<T>& pr, int64_t begin, int64_t end) {
  const int64_t C = pr.C;
  const float inv_c = 1.0f / static_cast<float>(C);
  float v[4 * kLanes];
  for (int64_t t = begin; t < end; ++t) {
    float mean = 0.0f;
    for (int64_t c = 0; c < C; ++c) {
      v[c] = math::AsFloat(pr.x[t * C + c]);
      if (pr.r) v[c] += math::AsFloat(pr.r[t * C + c]);
      mean += v[c];
    }
    mean *= inv_c;
    float var = 0.0f;
    for (int64_t c = 0; c < C; ++c) {
      v[c] -= mean;
      var += v[c] * v[c];
    }
    const float inv_std = 1.0f / std::sqrt(var * inv_c + pr.eps);
    for (int64_t c = 0; c < C; ++c) math::StoreAs(v[c] * inv_std * pr.weight[c] + pr.bias[c], pr.out + t * C + c);
  }
}

// ---- Vector loop: each token's channels in n vectors, the mean and variance from two passes over
// registers (the lanes summed at the end).
template <typename T>
RAYFUSION_CPU_CLONES void AddLayerNormRows(const LayerNormProblem<T>& pr, int64_t begin, int64_t end) {
  const T* x = pr.x;
  const T* r = pr.r;
  const int64_t C = pr.C, n = C / kLanes;
  VecF w[4], b[4];
  for (int64_t i = 0; i < n; ++i) {
    w[i] = LoadVec(pr.weight + i * kLanes);
    b[i] = LoadVec(pr.bias + i * kLanes);
  }
  const float inv_c = 1.0f / static_cast<float>(C);
  for (int64_t t = begin; t < end; ++t) {
    VecF v[4], sum = VecF{};
    for (int64_t i = 0; i < n; ++i) {
      v[i] = LoadVec(x + t * C + i * kLanes);
      if (r) v[i] += LoadVec(r + t * C + i * kLanes);
      sum += v[i];
    }
    float mean = 0.0f;
    for (int l = 0; l < kLanes; ++l) mean += sum[l];
    mean *= inv_c;
    VecF sq = VecF{};
    for (int64_t i = 0; i < n; ++i) {
      v[i] -= mean;
      sq += v[i] * v[i];
    }
    float var = 0.0f;
    for (int l = 0; l < kLanes; ++l) var += sq[l];
    const float inv_std = 1.0f / std::sqrt(var * inv_c + pr.eps);
    for (int64_t i = 0; i < n; ++i) StoreVec(v[i] * inv_std * w[i] + b[i], pr.out + t * C + i * kLanes);
  }
}

// ---- Forward (no backward: inference only).

template <typename T>
void RunRows(const LayerNormProblem<T>& problem, int64_t tokens, KernelPath path) {
  const auto rows = path == KernelPath::kVector ? &AddLayerNormRows<T> : &AddLayerNormRowsScalar<T>;
  at::parallel_for(0, tokens, 1024, [&](int64_t begin, int64_t end) { rows(problem, begin, end); });
}

torch::Tensor AddLayerNormCpu(const torch::Tensor& x, const torch::Tensor& residual, const torch::Tensor& weight,
                              const torch::Tensor& bias, double eps, KernelPath path) {
  RAYFUSION_RECORD_KERNEL("rayfusion::add_layer_norm", x);
  const int64_t C = x.size(-1);
  // The residual in x's type; bf16 rows in and out stay bf16 (bf16 inference), the statistics float.
  const torch::Tensor xc = x.contiguous(), rc = residual.defined() ? residual.to(x.scalar_type()).contiguous() : residual;
  const torch::Tensor w = weight.to(torch::kFloat32).contiguous(), b = bias.to(torch::kFloat32).contiguous();
  torch::Tensor out = torch::empty_like(xc, at::MemoryFormat::Contiguous);
  const float* wp = w.data_ptr<float>();
  const float* bp = b.data_ptr<float>();
  const float e = static_cast<float>(eps);
  if (x.scalar_type() == torch::kBFloat16) {
    RunRows(LayerNormProblem<uint16_t>{Bf16Bits(xc), rc.defined() ? Bf16Bits(rc) : nullptr, wp, bp, e, C, Bf16Bits(out)},
            xc.numel() / C, path);
  } else {
    RunRows(LayerNormProblem<float>{xc.data_ptr<float>(), DataOrNull<float>(rc), wp, bp, e, C, out.data_ptr<float>()},
            xc.numel() / C, path);
  }
  return out;
}

}  // namespace

// ---- The op (torch-op reference inline: layer_norm of the sum).

torch::Tensor AddLayerNorm(const torch::Tensor& x, const torch::Tensor& residual,
                           const std::vector<int64_t>& normalized_shape, const torch::Tensor& weight,
                           const torch::Tensor& bias, double eps) {
  const int64_t C = x.dim() > 0 ? x.size(-1) : 0;
  const bool fits = InferenceKernelFits(x, /*bf16=*/true) && normalized_shape.size() == 1 && normalized_shape[0] == C &&
                    C % kLanes == 0 && C > 0 && C <= 4 * kLanes && weight.defined() && bias.defined() &&
                    weight.numel() == C && bias.numel() == C && (!residual.defined() || residual.sizes() == x.sizes());
  const KernelPath path = PathWhere(fits);
  if (path == KernelPath::kTorchOps)
    return torch::layer_norm(residual.defined() ? x + residual : x, normalized_shape, weight, bias, eps);
  return AddLayerNormCpu(x, residual, weight, bias, eps, path);
}

}  // namespace kernels
}  // namespace rayfusion
