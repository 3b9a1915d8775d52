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
#include "models/kernels/vec.h"

namespace rayfusion {

namespace {

using cpu_math::AsFloat;
using cpu_math::Bf16Of;
using cpu_math::FloatOfBf16;
using cpu_math::RoundedBf16Bits;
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

// ATen's nearest source index (UpSample.h nearest_idx) for output `i` of `out` from `in`.
int64_t NearestSource(int64_t i, int64_t in, int64_t out) {
  if (out == in) return i;
  if (out == 2 * in) return i >> 1;
  const float scale = static_cast<float>(in) / static_cast<float>(out);
  return std::min(static_cast<int64_t>(__builtin_floorf(static_cast<float>(i) * scale)), in - 1);
}

// ELU (alpha 1) of z, vectorisable (ExpNonPositive).
inline __attribute__((always_inline)) float Elu(float z) {
  const float e = ExpNonPositive(z < 0.0f ? z : 0.0f) - 1.0f;
  return z > 0.0f ? z : e;
}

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

// A bf16 tensor's elements as their raw bits (c10::BFloat16 is one uint16_t).
uint16_t* Bf16Bits(const torch::Tensor& t) {
  static_assert(sizeof(c10::BFloat16) == sizeof(uint16_t), "c10::BFloat16 is 16 bits");
  return reinterpret_cast<uint16_t*>(t.data_ptr<c10::BFloat16>());
}

// Output voxels [begin, end) of the flattened B x D2 x h2 x w2 voxels of MaxPoolVolume2Cpu: the channel-wise
// max of the (up to) 2 x 2 x 2 input voxels, C contiguous values each (channels-last, float or raw bf16
// bits), taken as floats in `acc` (C floats) and written back exactly (a max of bf16 values is one of
// them); NaN wins, as in max_pool2d.
template <typename T>
inline __attribute__((always_inline)) void MaxPoolVoxelsOf(const T* in, T* out, int64_t C, int64_t D, int64_t h,
                                                           int64_t w, int64_t begin, int64_t end,
                                                           float* __restrict__ acc) {
  const int64_t D2 = (D + 1) / 2, h2 = (h + 1) / 2, w2 = (w + 1) / 2;
  for (int64_t o = begin; o < end; ++o) {
    const int64_t x2 = o % w2, y2 = (o / w2) % h2, d2 = (o / (w2 * h2)) % D2, b = o / (w2 * h2 * D2);
    bool first = true;
    for (int64_t d = 2 * d2; d < std::min(2 * d2 + 2, D); ++d)
      for (int64_t y = 2 * y2; y < std::min(2 * y2 + 2, h); ++y)
        for (int64_t x = 2 * x2; x < std::min(2 * x2 + 2, w); ++x) {
          const T* __restrict__ src = in + (((b * D + d) * h + y) * w + x) * C;
          if (first) {
            for (int64_t c = 0; c < C; ++c) acc[c] = AsFloat(src[c]);
            first = false;
          } else {
            for (int64_t c = 0; c < C; ++c) {
              const float a = AsFloat(src[c]);
              acc[c] = (a > acc[c] || a != a) ? a : acc[c];
            }
          }
        }
    T* __restrict__ dst = out + o * C;
    for (int64_t c = 0; c < C; ++c) StoreAs(acc[c], dst + c);
  }
}

// MaxPoolVoxelsOf compiled per CPU target (RAYFUSION_CPU_CLONES) for each element type.
RAYFUSION_CPU_CLONES void MaxPoolVoxels(const float* in, float* out, int64_t C, int64_t D, int64_t h, int64_t w,
                                        int64_t begin, int64_t end, float* acc) {
  MaxPoolVoxelsOf(in, out, C, D, h, w, begin, end, acc);
}
RAYFUSION_CPU_CLONES void MaxPoolVoxels(const uint16_t* in, uint16_t* out, int64_t C, int64_t D, int64_t h, int64_t w,
                                        int64_t begin, int64_t end, float* acc) {
  MaxPoolVoxelsOf(in, out, C, D, h, w, begin, end, acc);
}

RAYFUSION_CPU_CLONES void EluRange(float* x, int64_t begin, int64_t end) {
  for (int64_t i = begin; i < end; ++i) x[i] = Elu(x[i]);
}

// bf16 values (raw bits): ELU in float, rounded once to bf16 (as torch's bf16 ELU), kRayLanes values at a
// time in the attention's vector types (a loop through a float block did not vectorise the conversions
// well: 1.8x the float ELU's time for half its bytes).
RAYFUSION_CPU_CLONES void EluRange(uint16_t* x, int64_t begin, int64_t end) {
  typedef uint16_t VecU16 __attribute__((vector_size(kRayLanes * sizeof(uint16_t))));
  typedef uint32_t VecU32 __attribute__((vector_size(kRayLanes * sizeof(uint32_t))));
  int64_t i = begin;
  for (; i + kRayLanes <= end; i += kRayLanes) {
    VecU16 raw;
    __builtin_memcpy(&raw, x + i, sizeof(raw));
    const VecF z = __builtin_bit_cast(VecF, __builtin_convertvector(raw, VecU32) << 16);
    const VecF y = z > 0.0f ? z : ExpNonPositive(z < 0.0f ? z : VecF{}) - 1.0f;
    const VecU32 rounded = RoundedBf16Bits(__builtin_bit_cast(VecU32, y));
    const VecU16 out = __builtin_convertvector(y != y ? VecU32{} + 0x7FC0u : rounded, VecU16);
    __builtin_memcpy(x + i, &out, sizeof(out));
  }
  for (; i < end; ++i) x[i] = Bf16Of(Elu(FloatOfBf16(x[i])));
}

// NearestSource of every output index 0..out-1.
std::vector<int64_t> NearestSources(int64_t in, int64_t out) {
  std::vector<int64_t> sources(static_cast<size_t>(out));
  for (int64_t i = 0; i < out; ++i) sources[static_cast<size_t>(i)] = NearestSource(i, in, out);
  return sources;
}

}  // namespace

bool UseCpuInferenceKernel(const torch::Tensor& q) { return kernels::InferenceKernelFits(q); }

bool UseCpuVolumeInferenceKernel(const torch::Tensor& t) { return kernels::InferenceKernelFits(t, /*bf16=*/true); }

namespace {

template <typename T>
void CatUpsampledNearestRows(const torch::Tensor& skip, const torch::Tensor& coarse, torch::Tensor& out) {
  const int64_t B = skip.size(0), Cs = skip.size(1), D = skip.size(2), h = skip.size(3), w = skip.size(4);
  const int64_t Cc = coarse.size(1), Dc = coarse.size(2), hc = coarse.size(3), wc = coarse.size(4), C = Cs + Cc;
  const std::vector<int64_t> source_x = NearestSources(wc, w);
  const T* sp = skip.data_ptr<T>();
  const T* cp = coarse.data_ptr<T>();
  T* op = out.data_ptr<T>();
  // One task per output row (b, d, y) of w voxels; each voxel is two contiguous channel runs.
  at::parallel_for(0, B * D * h, 16, [&](int64_t begin, int64_t end) {
    for (int64_t row = begin; row < end; ++row) {
      const int64_t b = row / (D * h), d = (row / h) % D, y = row % h;
      const T* coarse_row = cp + ((b * Dc + NearestSource(d, Dc, D)) * hc + NearestSource(y, hc, h)) * wc * Cc;
      const T* skip_row = sp + row * w * Cs;
      T* o = op + row * w * C;
      for (int64_t x = 0; x < w; ++x, o += C) {
        std::copy(skip_row + x * Cs, skip_row + (x + 1) * Cs, o);
        const T* c = coarse_row + source_x[static_cast<size_t>(x)] * Cc;
        std::copy(c, c + Cc, o + Cs);
      }
    }
  });
}

}  // namespace

torch::Tensor CatUpsampledNearestCpu(const torch::Tensor& skip_in, const torch::Tensor& coarse_in) {
  RAYFUSION_CHECK(skip_in.dim() == 5 && coarse_in.dim() == 5 && skip_in.size(0) == coarse_in.size(0) &&
                      skip_in.scalar_type() == coarse_in.scalar_type() &&
                      (skip_in.scalar_type() == torch::kFloat32 || skip_in.scalar_type() == torch::kBFloat16),
                  "upsample + concatenate kernel: expected float or bf16 volumes B x C x D x h x w of one batch and "
                  "type, got ", skip_in.sizes(), " ", skip_in.scalar_type(), " and ", coarse_in.sizes(), " ",
                  coarse_in.scalar_type());
  const torch::Tensor skip = skip_in.contiguous(at::MemoryFormat::ChannelsLast3d);
  const torch::Tensor coarse = coarse_in.contiguous(at::MemoryFormat::ChannelsLast3d);
  torch::Tensor out = torch::empty({skip.size(0), skip.size(1) + coarse.size(1), skip.size(2), skip.size(3), skip.size(4)},
                                   skip.options().memory_format(at::MemoryFormat::ChannelsLast3d));
  if (skip.scalar_type() == torch::kBFloat16) {
    CatUpsampledNearestRows<c10::BFloat16>(skip, coarse, out);
  } else {
    CatUpsampledNearestRows<float>(skip, coarse, out);
  }
  return out;
}

CatUpsampledNearestGrads CatUpsampledNearestBackwardCpu(const torch::Tensor& grad_in, int64_t skip_channels,
                                                        at::IntArrayRef coarse_sizes) {
  RAYFUSION_CHECK(grad_in.dim() == 5 && grad_in.scalar_type() == torch::kFloat32 && coarse_sizes.size() == 5 &&
                      coarse_sizes[0] == grad_in.size(0) && skip_channels >= 0 &&
                      skip_channels + coarse_sizes[1] == grad_in.size(1),
                  "upsample + concatenate backward kernel: gradient ", grad_in.sizes(), " does not match ",
                  skip_channels, " skip channels and a coarse volume of ", coarse_sizes);
  const torch::Tensor grad = grad_in.contiguous(at::MemoryFormat::ChannelsLast3d);
  const int64_t B = grad.size(0), C = grad.size(1), D = grad.size(2), h = grad.size(3), w = grad.size(4);
  const int64_t Cs = skip_channels, Cc = coarse_sizes[1], Dc = coarse_sizes[2], hc = coarse_sizes[3],
                wc = coarse_sizes[4];
  const auto cl3d = grad.options().memory_format(at::MemoryFormat::ChannelsLast3d);
  torch::Tensor grad_skip = torch::empty({B, Cs, D, h, w}, cl3d);
  torch::Tensor grad_coarse = torch::empty(coarse_sizes, cl3d).zero_();  // torch::zeros drops the memory format
  const float* gp = grad.data_ptr<float>();
  float* sp = grad_skip.data_ptr<float>();
  float* cp = grad_coarse.data_ptr<float>();
  at::parallel_for(0, B * D * h, 16, [&](int64_t begin, int64_t end) {
    for (int64_t row = begin; row < end; ++row) {
      const float* g = gp + row * w * C;
      float* s = sp + row * w * Cs;
      for (int64_t x = 0; x < w; ++x) std::copy(g + x * C, g + x * C + Cs, s + x * Cs);
    }
  });
  // The fine planes and rows that copy each coarse plane and row (nearest sources are monotone).
  std::vector<std::vector<int64_t>> fine_d(static_cast<size_t>(Dc)), fine_y(static_cast<size_t>(hc));
  for (int64_t d = 0; d < D; ++d) fine_d[static_cast<size_t>(NearestSource(d, Dc, D))].push_back(d);
  for (int64_t y = 0; y < h; ++y) fine_y[static_cast<size_t>(NearestSource(y, hc, h))].push_back(y);
  const std::vector<int64_t> source_x = NearestSources(wc, w);
  // One task per coarse row (b, dc, yc): it alone writes that row, summing its fine rows in order.
  at::parallel_for(0, B * Dc * hc, 4, [&](int64_t begin, int64_t end) {
    for (int64_t crow = begin; crow < end; ++crow) {
      const int64_t b = crow / (Dc * hc), dc = (crow / hc) % Dc, yc = crow % hc;
      float* coarse_row = cp + crow * wc * Cc;
      for (int64_t d : fine_d[static_cast<size_t>(dc)]) {
        for (int64_t y : fine_y[static_cast<size_t>(yc)]) {
          const float* g = gp + ((b * D + d) * h + y) * w * C + Cs;
          for (int64_t x = 0; x < w; ++x, g += C) {
            float* c = coarse_row + source_x[static_cast<size_t>(x)] * Cc;
            for (int64_t k = 0; k < Cc; ++k) c[k] += g[k];
          }
        }
      }
    }
  });
  return {grad_skip, grad_coarse};
}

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

torch::Tensor MaxPoolVolume2Cpu(const torch::Tensor& volume) {
  RAYFUSION_CHECK(volume.dim() == 5 && volume.device().is_cpu(), "volume max-pool kernel: expected a CPU B x C x D x h x w "
                  "volume, got ", volume.sizes());
  const std::vector<c10::IValue> profiled_inputs = {volume};
  RECORD_FUNCTION("rayfusion::max_pool_volume2", profiled_inputs);
  const torch::Tensor v =
      (volume.scalar_type() == torch::kBFloat16 ? volume : volume.to(torch::kFloat32)).contiguous(at::MemoryFormat::ChannelsLast3d);
  const int64_t B = v.size(0), C = v.size(1), D = v.size(2), h = v.size(3), w = v.size(4);
  torch::Tensor out = torch::empty({B, C, (D + 1) / 2, (h + 1) / 2, (w + 1) / 2},
                                   v.options().memory_format(at::MemoryFormat::ChannelsLast3d));
  at::parallel_for(0, out.numel() / C, 256, [&](int64_t begin, int64_t end) {
    std::vector<float> acc(static_cast<size_t>(C));
    if (v.scalar_type() == torch::kBFloat16) {
      MaxPoolVoxels(Bf16Bits(v), Bf16Bits(out), C, D, h, w, begin, end, acc.data());
    } else {
      MaxPoolVoxels(v.data_ptr<float>(), out.data_ptr<float>(), C, D, h, w, begin, end, acc.data());
    }
  });
  return out;
}

torch::Tensor& EluInPlaceCpu(torch::Tensor& t) {
  const bool bf16 = t.scalar_type() == torch::kBFloat16;
  if (!t.device().is_cpu() || (t.scalar_type() != torch::kFloat32 && !bf16) || !t.is_non_overlapping_and_dense()) {
    torch::elu_(t);
    return t;
  }
  const std::vector<c10::IValue> profiled_inputs = {t};
  RECORD_FUNCTION("rayfusion::elu_", profiled_inputs);
  // Dense: the storage run from data_ptr holds exactly the numel elements.
  at::parallel_for(0, t.numel(), 32768, [&](int64_t begin, int64_t end) {
    if (bf16) {
      EluRange(Bf16Bits(t), begin, end);
    } else {
      EluRange(t.data_ptr<float>(), begin, end);
    }
  });
  return t;
}

}  // namespace rayfusion
