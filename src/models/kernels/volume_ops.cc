#include "models/kernels/volume_ops.h"

#include <ATen/Parallel.h>

#include <algorithm>
#include <vector>

#include "core/error.h"
#include "models/kernels/kernel_path.h"
#include "models/kernels/tensor_access.h"
#include "models/kernels/vec.h"
#include "models/volume_layout.h"

namespace rayfusion {
namespace kernels {

namespace {

namespace F = torch::nn::functional;
using math::AsFloat;
using math::StoreAs;

// ---- Problems.

// The upsample-and-concatenate's shapes: skip B x Cs x D x h x w, coarse B x Cc x Dc x hc x wc, out
// B x (Cs + Cc) x D x h x w, all channels-last.
struct CatShape {
  int64_t B, Cs, D, h, w, Cc, Dc, hc, wc;
  int64_t C() const { return Cs + Cc; }
};

// ATen's nearest source index (UpSample.h nearest_idx) for output `i` of `out` from `in`.
int64_t NearestSource(int64_t i, int64_t in, int64_t out) {
  if (out == in) return i;
  if (out == 2 * in) return i >> 1;
  const float scale = static_cast<float>(in) / static_cast<float>(out);
  return std::min(static_cast<int64_t>(__builtin_floorf(static_cast<float>(i) * scale)), in - 1);
}

// NearestSource of every output index 0..out-1.
std::vector<int64_t> NearestSources(int64_t in, int64_t out) {
  std::vector<int64_t> sources(static_cast<size_t>(out));
  for (int64_t i = 0; i < out; ++i) sources[static_cast<size_t>(i)] = NearestSource(i, in, out);
  return sources;
}

// ---- Scalar loops.

// Output rows [begin, end) of the B x D x h rows of w voxels; each voxel is two contiguous channel runs.
template <typename T>
inline __attribute__((always_inline)) void CatRowsLoop(const CatShape& s, const T* sp, const T* cp,
                                                       const std::vector<int64_t>& source_x, T* op, int64_t begin,
                                                       int64_t end) {
  const int64_t C = s.C();
  for (int64_t row = begin; row < end; ++row) {
    const int64_t b = row / (s.D * s.h), d = (row / s.h) % s.D, y = row % s.h;
    const T* coarse_row =
        cp + ((b * s.Dc + NearestSource(d, s.Dc, s.D)) * s.hc + NearestSource(y, s.hc, s.h)) * s.wc * s.Cc;
    const T* skip_row = sp + row * s.w * s.Cs;
    T* o = op + row * s.w * C;
    for (int64_t x = 0; x < s.w; ++x, o += C) {
      std::copy(skip_row + x * s.Cs, skip_row + (x + 1) * s.Cs, o);
      const T* c = coarse_row + source_x[static_cast<size_t>(x)] * s.Cc;
      std::copy(c, c + s.Cc, o + s.Cs);
    }
  }
}

// The coarse volume's gradient for coarse rows [begin, end) of the B x Dc x hc rows: each summed by its own
// task over the fine rows that copied it, in order (no atomics).
inline __attribute__((always_inline)) void CatCoarseGradRowsLoop(const CatShape& s, const float* gp,
                                                                 const std::vector<std::vector<int64_t>>& fine_d,
                                                                 const std::vector<std::vector<int64_t>>& fine_y,
                                                                 const std::vector<int64_t>& source_x, float* cp,
                                                                 int64_t begin, int64_t end) {
  const int64_t C = s.C();
  for (int64_t crow = begin; crow < end; ++crow) {
    const int64_t b = crow / (s.Dc * s.hc), dc = (crow / s.hc) % s.Dc, yc = crow % s.hc;
    float* coarse_row = cp + crow * s.wc * s.Cc;
    for (int64_t d : fine_d[static_cast<size_t>(dc)]) {
      for (int64_t y : fine_y[static_cast<size_t>(yc)]) {
        const float* g = gp + ((b * s.D + d) * s.h + y) * s.w * C + s.Cs;
        for (int64_t x = 0; x < s.w; ++x, g += C) {
          float* c = coarse_row + source_x[static_cast<size_t>(x)] * s.Cc;
          for (int64_t k = 0; k < s.Cc; ++k) c[k] += g[k];
        }
      }
    }
  }
}

// Output voxels [begin, end) of the flattened B x D2 x h2 x w2 voxels of the max pool: the channel-wise max
// of the (up to) 2 x 2 x 2 input voxels, C contiguous values each (float or raw bf16 bits), taken as floats
// in `acc` (C floats) and written back exactly (a max of bf16 values is one of them); NaN wins, as in
// max_pool2d.
template <typename T>
inline __attribute__((always_inline)) void MaxPoolVoxelsLoop(const T* in, T* out, int64_t C, int64_t D, int64_t h,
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

// ELU in place on elements [begin, end); bf16 in float, rounded once to bf16 (as torch's bf16 ELU).
template <typename T>
inline __attribute__((always_inline)) void EluLoop(T* x, int64_t begin, int64_t end) {
  for (int64_t i = begin; i < end; ++i) StoreAs(math::Elu(AsFloat(x[i])), x + i);
}

// The loops compiled without the vectoriser.
template <typename T>
RAYFUSION_SCALAR_LOOP void CatRowsScalar(const CatShape& s, const T* sp, const T* cp,
                                         const std::vector<int64_t>& source_x, T* op, int64_t begin, int64_t end) {
  CatRowsLoop(s, sp, cp, source_x, op, begin, end);
}
RAYFUSION_SCALAR_LOOP void CatCoarseGradRowsScalar(const CatShape& s, const float* gp,
                                                   const std::vector<std::vector<int64_t>>& fine_d,
                                                   const std::vector<std::vector<int64_t>>& fine_y,
                                                   const std::vector<int64_t>& source_x, float* cp, int64_t begin,
                                                   int64_t end) {
  CatCoarseGradRowsLoop(s, gp, fine_d, fine_y, source_x, cp, begin, end);
}
template <typename T>
RAYFUSION_SCALAR_LOOP void MaxPoolVoxelsScalar(const T* in, T* out, int64_t C, int64_t D, int64_t h, int64_t w,
                                               int64_t begin, int64_t end, float* acc) {
  MaxPoolVoxelsLoop(in, out, C, D, h, w, begin, end, acc);
}
template <typename T>
RAYFUSION_SCALAR_LOOP void EluRangeScalar(T* x, int64_t begin, int64_t end) {
  EluLoop(x, begin, end);
}

// ---- Vector loops.

// The concatenation's copies and sums as compiled for the baseline CPU (memmove and GCC's vectorisation).
template <typename T>
void CatRows(const CatShape& s, const T* sp, const T* cp, const std::vector<int64_t>& source_x, T* op, int64_t begin,
             int64_t end) {
  CatRowsLoop(s, sp, cp, source_x, op, begin, end);
}
void CatCoarseGradRows(const CatShape& s, const float* gp, const std::vector<std::vector<int64_t>>& fine_d,
                       const std::vector<std::vector<int64_t>>& fine_y, const std::vector<int64_t>& source_x,
                       float* cp, int64_t begin, int64_t end) {
  CatCoarseGradRowsLoop(s, gp, fine_d, fine_y, source_x, cp, begin, end);
}

// The max pool compiled per CPU target for each element type.
RAYFUSION_CPU_CLONES void MaxPoolVoxels(const float* in, float* out, int64_t C, int64_t D, int64_t h, int64_t w,
                                        int64_t begin, int64_t end, float* acc) {
  MaxPoolVoxelsLoop(in, out, C, D, h, w, begin, end, acc);
}
RAYFUSION_CPU_CLONES void MaxPoolVoxels(const uint16_t* in, uint16_t* out, int64_t C, int64_t D, int64_t h, int64_t w,
                                        int64_t begin, int64_t end, float* acc) {
  MaxPoolVoxelsLoop(in, out, C, D, h, w, begin, end, acc);
}

RAYFUSION_CPU_CLONES void EluRange(float* x, int64_t begin, int64_t end) {
  for (int64_t i = begin; i < end; ++i) x[i] = math::Elu(x[i]);
}

// bf16 values (raw bits): kLanes values at a time in vec.h's types (a loop through a float block did not
// vectorise the conversions well: 1.8x the float ELU's time for half its bytes), the rest as the scalar loop.
RAYFUSION_CPU_CLONES void EluRange(uint16_t* x, int64_t begin, int64_t end) {
  using vec::VecF;
  using vec::VecU16;
  using vec::VecU32;
  int64_t i = begin;
  for (; i + vec::kLanes <= end; i += vec::kLanes) {
    VecU16 raw;
    __builtin_memcpy(&raw, x + i, sizeof(raw));
    const VecF z = __builtin_bit_cast(VecF, __builtin_convertvector(raw, VecU32) << 16);
    const VecF y = z > 0.0f ? z : vec::ExpNonPositive(z < 0.0f ? z : VecF{}) - 1.0f;
    const VecU32 rounded = math::RoundedBf16Bits(__builtin_bit_cast(VecU32, y));
    const VecU16 out = __builtin_convertvector(y != y ? VecU32{} + 0x7FC0u : rounded, VecU16);
    __builtin_memcpy(x + i, &out, sizeof(out));
  }
  for (; i < end; ++i) x[i] = math::Bf16Of(math::Elu(math::FloatOfBf16(x[i])));
}

// ---- Forward.

torch::Tensor CatUpsampledNearestCpu(const torch::Tensor& skip_in, const torch::Tensor& coarse_in, KernelPath path) {
  RAYFUSION_CHECK(skip_in.dim() == 5 && coarse_in.dim() == 5 && skip_in.size(0) == coarse_in.size(0) &&
                      skip_in.scalar_type() == coarse_in.scalar_type() &&
                      (skip_in.scalar_type() == torch::kFloat32 || skip_in.scalar_type() == torch::kBFloat16),
                  "upsample + concatenate kernel: expected float or bf16 volumes B x C x D x h x w of one batch and "
                  "type, got ", skip_in.sizes(), " ", skip_in.scalar_type(), " and ", coarse_in.sizes(), " ",
                  coarse_in.scalar_type());
  const torch::Tensor skip = skip_in.contiguous(at::MemoryFormat::ChannelsLast3d);
  const torch::Tensor coarse = coarse_in.contiguous(at::MemoryFormat::ChannelsLast3d);
  const CatShape s{skip.size(0),   skip.size(1),   skip.size(2),   skip.size(3),  skip.size(4),
                   coarse.size(1), coarse.size(2), coarse.size(3), coarse.size(4)};
  torch::Tensor out = torch::empty({s.B, s.C(), s.D, s.h, s.w}, skip.options().memory_format(at::MemoryFormat::ChannelsLast3d));
  const std::vector<int64_t> source_x = NearestSources(s.wc, s.w);
  const bool vector = path == KernelPath::kVector;
  at::parallel_for(0, s.B * s.D * s.h, 16, [&](int64_t begin, int64_t end) {
    if (skip.scalar_type() == torch::kBFloat16) {
      (vector ? CatRows<uint16_t> : CatRowsScalar<uint16_t>)(s, Bf16Bits(skip), Bf16Bits(coarse), source_x,
                                                              Bf16Bits(out), begin, end);
    } else {
      (vector ? CatRows<float> : CatRowsScalar<float>)(s, skip.data_ptr<float>(), coarse.data_ptr<float>(), source_x,
                                                        out.data_ptr<float>(), begin, end);
    }
  });
  return out;
}

// One task's voxels or elements of the max pool and the ELU on the path's loop, for either element type.
template <typename T>
void PoolVoxels(bool vector, const T* in, T* out, int64_t C, int64_t D, int64_t h, int64_t w, int64_t begin,
                int64_t end, float* acc) {
  if (vector) {
    MaxPoolVoxels(in, out, C, D, h, w, begin, end, acc);
  } else {
    MaxPoolVoxelsScalar(in, out, C, D, h, w, begin, end, acc);
  }
}
template <typename T>
void EluElements(bool vector, T* x, int64_t begin, int64_t end) {
  if (vector) {
    EluRange(x, begin, end);
  } else {
    EluRangeScalar(x, begin, end);
  }
}

torch::Tensor MaxPoolVolume2Cpu(const torch::Tensor& volume, KernelPath path) {
  RAYFUSION_RECORD_KERNEL("rayfusion::max_pool_volume2", volume);
  const torch::Tensor v = (volume.scalar_type() == torch::kBFloat16 ? volume : volume.to(torch::kFloat32))
                              .contiguous(at::MemoryFormat::ChannelsLast3d);
  const int64_t B = v.size(0), C = v.size(1), D = v.size(2), h = v.size(3), w = v.size(4);
  torch::Tensor out = torch::empty({B, C, (D + 1) / 2, (h + 1) / 2, (w + 1) / 2},
                                   v.options().memory_format(at::MemoryFormat::ChannelsLast3d));
  const bool vector = path == KernelPath::kVector;
  at::parallel_for(0, out.numel() / C, 256, [&](int64_t begin, int64_t end) {
    std::vector<float> acc(static_cast<size_t>(C));
    if (v.scalar_type() == torch::kBFloat16) {
      PoolVoxels(vector, Bf16Bits(v), Bf16Bits(out), C, D, h, w, begin, end, acc.data());
    } else {
      PoolVoxels(vector, v.data_ptr<float>(), out.data_ptr<float>(), C, D, h, w, begin, end, acc.data());
    }
  });
  return out;
}

torch::Tensor& EluInPlaceCpu(torch::Tensor& t, KernelPath path) {
  RAYFUSION_RECORD_KERNEL("rayfusion::elu_", t);
  // Dense: the storage run from data_ptr holds exactly the numel elements.
  const bool vector = path == KernelPath::kVector;
  at::parallel_for(0, t.numel(), 32768, [&](int64_t begin, int64_t end) {
    if (t.scalar_type() == torch::kBFloat16) {
      EluElements(vector, Bf16Bits(t), begin, end);
    } else {
      EluElements(vector, t.data_ptr<float>(), begin, end);
    }
  });
  return t;
}

// ---- Backward.

// The concatenation's gradients for its gradient grad_out (B x (Cs + Cc) x D x h x w): the skip's is the
// first Cs channels, the coarse volume's (`coarse_sizes`) the sum of the gradients of the fine voxels that
// copied each coarse voxel (as upsample_nearest3d's backward). Both ChannelsLast3d.
struct CatGrads {
  torch::Tensor skip, coarse;
};
CatGrads CatUpsampledNearestBackwardCpu(const torch::Tensor& grad_in, int64_t skip_channels,
                                        at::IntArrayRef coarse_sizes, KernelPath path) {
  RAYFUSION_CHECK(grad_in.dim() == 5 && grad_in.scalar_type() == torch::kFloat32 && coarse_sizes.size() == 5 &&
                      coarse_sizes[0] == grad_in.size(0) && skip_channels >= 0 &&
                      skip_channels + coarse_sizes[1] == grad_in.size(1),
                  "upsample + concatenate backward kernel: gradient ", grad_in.sizes(), " does not match ",
                  skip_channels, " skip channels and a coarse volume of ", coarse_sizes);
  const torch::Tensor grad = grad_in.contiguous(at::MemoryFormat::ChannelsLast3d);
  const CatShape s{grad.size(0),   skip_channels,   grad.size(2),    grad.size(3),  grad.size(4),
                   coarse_sizes[1], coarse_sizes[2], coarse_sizes[3], coarse_sizes[4]};
  const int64_t C = s.C();
  const auto cl3d = grad.options().memory_format(at::MemoryFormat::ChannelsLast3d);
  torch::Tensor grad_skip = torch::empty({s.B, s.Cs, s.D, s.h, s.w}, cl3d);
  torch::Tensor grad_coarse = torch::empty(coarse_sizes, cl3d).zero_();  // torch::zeros drops the memory format
  const float* gp = grad.data_ptr<float>();
  float* sp = grad_skip.data_ptr<float>();
  at::parallel_for(0, s.B * s.D * s.h, 16, [&](int64_t begin, int64_t end) {
    for (int64_t row = begin; row < end; ++row) {
      const float* g = gp + row * s.w * C;
      float* o = sp + row * s.w * s.Cs;
      for (int64_t x = 0; x < s.w; ++x) std::copy(g + x * C, g + x * C + s.Cs, o + x * s.Cs);
    }
  });
  // The fine planes and rows that copy each coarse plane and row (nearest sources are monotone).
  std::vector<std::vector<int64_t>> fine_d(static_cast<size_t>(s.Dc)), fine_y(static_cast<size_t>(s.hc));
  for (int64_t d = 0; d < s.D; ++d) fine_d[static_cast<size_t>(NearestSource(d, s.Dc, s.D))].push_back(d);
  for (int64_t y = 0; y < s.h; ++y) fine_y[static_cast<size_t>(NearestSource(y, s.hc, s.h))].push_back(y);
  const std::vector<int64_t> source_x = NearestSources(s.wc, s.w);
  const auto rows = path == KernelPath::kVector ? &CatCoarseGradRows : &CatCoarseGradRowsScalar;
  float* cp = grad_coarse.data_ptr<float>();
  at::parallel_for(0, s.B * s.Dc * s.hc, 4, [&](int64_t begin, int64_t end) {
    rows(s, gp, fine_d, fine_y, source_x, cp, begin, end);
  });
  return {grad_skip, grad_coarse};
}

using torch::autograd::AutogradContext;
using torch::autograd::tensor_list;

class CatUpsampledNearestFunction : public torch::autograd::Function<CatUpsampledNearestFunction> {
 public:
  static torch::Tensor forward(AutogradContext* ctx, const torch::Tensor& skip, const torch::Tensor& coarse,
                               int64_t path) {
    ctx->saved_data["skip_channels"] = skip.size(1);
    ctx->saved_data["coarse_sizes"] = coarse.sizes().vec();
    ctx->saved_data["path"] = path;
    return CatUpsampledNearestCpu(skip, coarse, static_cast<KernelPath>(path));
  }

  static tensor_list backward(AutogradContext* ctx, tensor_list grad_outputs) {
    auto [skip, coarse] = CatUpsampledNearestBackwardCpu(grad_outputs[0], ctx->saved_data["skip_channels"].toInt(),
                                                         ctx->saved_data["coarse_sizes"].toIntVector(),
                                                         static_cast<KernelPath>(ctx->saved_data["path"].toInt()));
    return {skip, coarse, torch::Tensor()};
  }
};

// ---- Torch-op references.

// Max over 2x2x2 = max over the 2x2 (h, w) window of each plane, then over pairs of planes; ceil mode keeps
// the odd last row / column / plane in both.
torch::Tensor MaxPoolVolume2TorchOps(const torch::Tensor& volume) {
  const int64_t B = volume.size(0), h = volume.size(3), w = volume.size(4);
  const torch::Tensor spatial =
      FromPlaneView(F::max_pool2d(PlaneView(volume), F::MaxPool2dFuncOptions(2).ceil_mode(true)), B);
  const int64_t h2 = (h + 1) / 2, w2 = (w + 1) / 2;
  const torch::Tensor depth = F::max_pool2d(RayView(spatial), F::MaxPool2dFuncOptions({2, 1}).ceil_mode(true));
  return FromRayView(depth, h2, w2);
}

void CheckVolume(const torch::Tensor& v, const char* what) {
  RAYFUSION_CHECK(v.dim() == 5, what, ": expected a B x C x D x h x w volume, got ", v.sizes());
}

}  // namespace

// ---- The ops.

torch::Tensor CatSkipAndUpsampled(const torch::Tensor& skip, const torch::Tensor& coarse) {
  CheckVolume(skip, "CatSkipAndUpsampled");
  CheckVolume(coarse, "CatSkipAndUpsampled");
  const bool inference = InferenceKernelFits(skip, /*bf16=*/true) && skip.scalar_type() == coarse.scalar_type();
  const bool training = !inference && TrainingKernelFits(skip) && coarse.scalar_type() == torch::kFloat32;
  const KernelPath path = PathWhere(inference || training);
  if (path == KernelPath::kTorchOps)
    return CatChannels({skip, UpsampleNearestVolume(coarse, {skip.size(2), skip.size(3), skip.size(4)})});
  if (inference) return CatUpsampledNearestCpu(skip, coarse, path);
  return CatUpsampledNearestFunction::apply(skip, coarse, static_cast<int64_t>(path));
}

torch::Tensor MaxPoolVolume2(const torch::Tensor& volume) {
  CheckVolume(volume, "MaxPoolVolume2");
  const KernelPath path = PathWhere(InferenceKernelFits(volume, /*bf16=*/true));
  if (path == KernelPath::kTorchOps) return MaxPoolVolume2TorchOps(volume);
  return MaxPoolVolume2Cpu(volume, path);
}

torch::Tensor& EluInPlace(torch::Tensor& t) {
  const KernelPath path = PathWhere(InferenceKernelFits(t, /*bf16=*/true) && t.is_non_overlapping_and_dense());
  if (path == KernelPath::kTorchOps) return torch::elu_(t);
  return EluInPlaceCpu(t, path);
}

}  // namespace kernels
}  // namespace rayfusion
