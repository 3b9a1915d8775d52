#include "models/cpu_kernels.h"

#include <ATen/Parallel.h>
#include <ATen/record_function.h>

#include <algorithm>
#if defined(__x86_64__)
#include <immintrin.h>
#endif
#include <array>
#include <cmath>
#include <vector>

#include "core/error.h"
#include "models/cpu_kernel_math.h"
#include "models/kernels/kernel_path.h"
#include "models/kernels/tensor_access.h"
#include "models/kernels/vec.h"

namespace rayfusion {

namespace {

using cpu_math::AsFloat;
using cpu_math::Bf16Of;
using cpu_math::FloatOfBf16;
using cpu_math::RoundedBf16Bits;
using kernels::Bf16Bits;
using cpu_math::StoreAs;
using cpu_math::ChannelsLastFloat;
using cpu_math::ExpNonPositive;
using cpu_math::ExpReduced;

// The 16-lane vector types and helpers (kernels/vec.h).
constexpr int64_t kRayLanes = kernels::vec::kLanes;
using kernels::vec::ExpNonPositive;
using kernels::vec::LoadVec;
using kernels::vec::StoreVec;
using kernels::vec::VecF;
using kernels::vec::VecU16;
using kernels::vec::VecU32;

// LayerNorm of x + r (r may be null) over rows of C = 16 n channels (n <= 4), tokens [begin, end): each
// token's channels in n vectors, the mean and variance from two passes over registers.
// T: float, or uint16_t for bf16 (raw bits) in and out, the statistics in float.
template <typename T>
RAYFUSION_CPU_CLONES void AddLayerNormRows(const T* x, const T* r, const float* weight, const float* bias,
                                           float eps, int64_t C, T* out, int64_t begin, int64_t end) {
  const int64_t n = C / kRayLanes;
  VecF w[4], b[4];
  for (int64_t i = 0; i < n; ++i) {
    w[i] = LoadVec(weight + i * kRayLanes);
    b[i] = LoadVec(bias + i * kRayLanes);
  }
  const float inv_c = 1.0f / static_cast<float>(C);
  for (int64_t t = begin; t < end; ++t) {
    VecF v[4], sum = VecF{};
    for (int64_t i = 0; i < n; ++i) {
      v[i] = LoadVec(x + t * C + i * kRayLanes);
      if (r) v[i] += LoadVec(r + t * C + i * kRayLanes);
      sum += v[i];
    }
    float mean = 0.0f;
    for (int l = 0; l < kRayLanes; ++l) mean += sum[l];
    mean *= inv_c;
    VecF sq = VecF{};
    for (int64_t i = 0; i < n; ++i) {
      v[i] -= mean;
      sq += v[i] * v[i];
    }
    float var = 0.0f;
    for (int l = 0; l < kRayLanes; ++l) var += sq[l];
    const float inv_std = 1.0f / std::sqrt(var * inv_c + eps);
    for (int64_t i = 0; i < n; ++i) StoreVec(v[i] * inv_std * w[i] + b[i], out + t * C + i * kRayLanes);
  }
}

}  // namespace

bool UseCpuInferenceKernel(const torch::Tensor& q) { return kernels::InferenceKernelFits(q); }

bool UseCpuVolumeInferenceKernel(const torch::Tensor& t) { return kernels::InferenceKernelFits(t, /*bf16=*/true); }


torch::Tensor AddLayerNormCpu(const torch::Tensor& x, const torch::Tensor& residual, const torch::Tensor& weight,
                              const torch::Tensor& bias, double eps) {
  const int64_t C = x.size(-1);
  const bool bf16 = x.scalar_type() == torch::kBFloat16;
  const bool fits = x.device().is_cpu() && (x.scalar_type() == torch::kFloat32 || bf16) && C % kRayLanes == 0 &&
                    C <= 4 * kRayLanes && weight.defined() && bias.defined() && weight.numel() == C &&
                    bias.numel() == C && (!residual.defined() || residual.sizes() == x.sizes());
  if (!fits) {
    const torch::Tensor sum = residual.defined() ? x + residual : x;
    return torch::layer_norm(sum, {C}, weight, bias, eps);
  }
  const std::vector<c10::IValue> profiled_inputs = {x};
  RECORD_FUNCTION("rayfusion::add_layer_norm", profiled_inputs);
  // The residual in x's type; bf16 rows in and out stay bf16 (bf16 inference), the statistics float.
  const torch::Tensor xc = x.contiguous(), rc = residual.defined() ? residual.to(x.scalar_type()).contiguous() : residual;
  const torch::Tensor w = weight.to(torch::kFloat32).contiguous(), b = bias.to(torch::kFloat32).contiguous();
  torch::Tensor out = torch::empty_like(xc, at::MemoryFormat::Contiguous);
  const float* wp = w.data_ptr<float>();
  const float* bp = b.data_ptr<float>();
  const float e = static_cast<float>(eps);
  at::parallel_for(0, xc.numel() / C, 1024, [&](int64_t begin, int64_t end) {
    if (bf16) {
      AddLayerNormRows(Bf16Bits(xc), rc.defined() ? Bf16Bits(rc) : nullptr, wp, bp, e, C, Bf16Bits(out), begin, end);
    } else {
      AddLayerNormRows(xc.data_ptr<float>(), rc.defined() ? rc.data_ptr<float>() : nullptr, wp, bp, e, C,
                       out.data_ptr<float>(), begin, end);
    }
  });
  return out;
}

}  // namespace rayfusion
