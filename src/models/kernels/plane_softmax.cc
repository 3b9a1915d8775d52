#include "models/kernels/plane_softmax.h"

#include <ATen/Parallel.h>

#include <algorithm>
#include <vector>

#include "core/error.h"
#include "models/compute_precision.h"
#include "models/depth_regression.h"
#include "models/kernels/kernel_path.h"
#include "models/kernels/tensor_access.h"
#include "models/kernels/vec.h"
#include "models/volume_layout.h"

namespace rayfusion {
namespace kernels {

namespace {

namespace F = torch::nn::functional;
using math::AsFloat;
using math::MaxOrNan;

// ---- Problem.

struct PlaneSoftmaxProblem {
  const void* taps;  // B D x h x w x 48 (channels-last), float or raw bf16 bits (taps_bf16)
  bool taps_bf16;
  const float* planes;     // D
  float* probabilities;    // B x D x 4h x 4w
  float* depth;            // B x 1 x 4h x 4w
  float* max_probability;  // B x 1 x 4h x 4w
  int64_t D, h, w;
};

// ---- Scalar loop.

// One quarter-resolution row's logits into the full-resolution score rows (D x 4w) of sub-row i: sub-pixel
// (i, j) of quarter pixel (y, x) is logit 4 i + j (ShufflePlaneLogits); its three depth taps come from
// planes d - 1, d and d + 1.
template <typename Tap>
inline __attribute__((always_inline)) void PlaneLogitRow(const Tap* taps, int64_t b, int64_t y, int64_t i,
                                                         int64_t D, int64_t h, int64_t w, float* __restrict__ scores) {
  const int64_t W = 4 * w;
  for (int64_t d = 0; d < D; ++d) {
    const Tap* here = taps + ((b * D + d) * h + y) * w * 48;
    const Tap* before = d > 0 ? here - h * w * 48 : nullptr;
    const Tap* after = d + 1 < D ? here + h * w * 48 : nullptr;
    for (int64_t j = 0; j < 4; ++j) {
      const int64_t s = 4 * i + j;
      float* __restrict__ dst = scores + d * W + j;
      for (int64_t x = 0; x < w; ++x) {
        float v = AsFloat(here[x * 48 + 16 + s]);
        if (before) v += AsFloat(before[x * 48 + s]);
        if (after) v += AsFloat(after[x * 48 + 32 + s]);
        dst[4 * x] = v;
      }
    }
  }
}

// Full-resolution rows [begin, end) of the flattened B x 4h rows; `scores` holds one row's D x 4w logits.
inline __attribute__((always_inline)) void PlaneSoftmaxRowsLoop(const PlaneSoftmaxProblem& pr, int64_t begin,
                                                                int64_t end) {
  const int64_t D = pr.D, h = pr.h, w = pr.w, H = 4 * h, W = 4 * w;
  std::vector<float> score_rows(static_cast<size_t>(D * W)), max_row(static_cast<size_t>(W)),
      sum_row(static_cast<size_t>(W));
  float* __restrict__ scores = score_rows.data();
  float* __restrict__ mx = max_row.data();
  float* __restrict__ sum = sum_row.data();
  for (int64_t row = begin; row < end; ++row) {
    const int64_t b = row / H, Y = row % H, y = Y / 4, i = Y % 4;
    if (pr.taps_bf16) {
      PlaneLogitRow(static_cast<const uint16_t*>(pr.taps), b, y, i, D, h, w, scores);
    } else {
      PlaneLogitRow(static_cast<const float*>(pr.taps), b, y, i, D, h, w, scores);
    }
    std::copy(scores, scores + W, mx);
    for (int64_t d = 1; d < D; ++d)
      for (int64_t X = 0; X < W; ++X) mx[X] = MaxOrNan(mx[X], scores[d * W + X]);
    std::fill(sum, sum + W, 0.0f);
    for (int64_t d = 0; d < D; ++d) {
      float* __restrict__ s = scores + d * W;
      for (int64_t X = 0; X < W; ++X) {
        s[X] = math::ExpNonPositive(s[X] - mx[X]);
        sum[X] += s[X];
      }
    }
    // The largest logit's exp is exactly 1: its probability, the maximum, is 1 / sum.
    float* __restrict__ max_p = pr.max_probability + b * H * W + Y * W;
    for (int64_t X = 0; X < W; ++X) max_p[X] = sum[X] = 1.0f / sum[X];
    float* __restrict__ depth = pr.depth + b * H * W + Y * W;
    std::fill(depth, depth + W, 0.0f);
    for (int64_t d = 0; d < D; ++d) {
      const float* __restrict__ s = scores + d * W;
      float* __restrict__ p = pr.probabilities + ((b * D + d) * H + Y) * W;
      const float z = pr.planes[d];
      for (int64_t X = 0; X < W; ++X) {
        p[X] = s[X] * sum[X];
        depth[X] += p[X] * z;
      }
    }
  }
}

RAYFUSION_SCALAR_LOOP void PlaneSoftmaxRowsScalar(const PlaneSoftmaxProblem& pr, int64_t begin, int64_t end) {
  PlaneSoftmaxRowsLoop(pr, begin, end);
}

// ---- Vector loop: the rows compiled per CPU target, GCC vectorising them over the pixels.

RAYFUSION_CPU_CLONES void PlaneSoftmaxRows(const PlaneSoftmaxProblem& pr, int64_t begin, int64_t end) {
  PlaneSoftmaxRowsLoop(pr, begin, end);
}

// ---- Forward (inference only: no backward).

PlaneSoftmaxMaps PlaneSoftmaxCpu(const torch::Tensor& taps_in, int64_t batch, const torch::Tensor& plane_depths_m,
                                 KernelPath path) {
  const int64_t D = plane_depths_m.numel();
  RAYFUSION_CHECK(taps_in.device().is_cpu() && taps_in.dim() == 4 && taps_in.size(1) == 48 && batch > 0 && D > 0 &&
                      taps_in.size(0) == batch * D,
                  "plane softmax kernel: taps must be a CPU (", batch, " x ", D, ") x 48 x h x w map, got ",
                  taps_in.sizes());
  RAYFUSION_RECORD_KERNEL("rayfusion::plane_softmax", taps_in);
  // bf16 taps (bf16 inference: the regression conv's own output) are read as they are, not cast first.
  const bool bf16 = taps_in.scalar_type() == torch::kBFloat16;
  const torch::Tensor taps = bf16 ? taps_in.contiguous(at::MemoryFormat::ChannelsLast) : ChannelsLastFloat(taps_in);
  const torch::Tensor planes = ContiguousFloat(plane_depths_m.cpu()).view({-1});
  const int64_t B = batch, h = taps.size(2), w = taps.size(3);
  const auto options = taps.options().dtype(torch::kFloat32).memory_format(at::MemoryFormat::Contiguous);
  PlaneSoftmaxMaps out{torch::empty({B, D, 4 * h, 4 * w}, options), torch::empty({B, 1, 4 * h, 4 * w}, options),
                       torch::empty({B, 1, 4 * h, 4 * w}, options)};
  const PlaneSoftmaxProblem problem{taps.data_ptr(),         bf16, planes.data_ptr<float>(), out.probabilities.data_ptr<float>(),
                                    out.depth_m.data_ptr<float>(), out.max_probability.data_ptr<float>(), D, h, w};
  const auto rows = path == KernelPath::kVector ? &PlaneSoftmaxRows : &PlaneSoftmaxRowsScalar;
  at::parallel_for(0, B * 4 * h, 8, [&](int64_t begin, int64_t end) { rows(problem, begin, end); });
  return out;
}

// The 3D conv as one conv2d of the planes: kernel depth j's 16 x C x 3 x 3 slice as output channels
// 16 j .. 16 j + 15.
PlaneSoftmaxMaps PlaneSoftmaxKernel(const torch::Tensor& volume, const torch::nn::Conv3d& conv,
                                    const DepthPlanes& planes, KernelPath path) {
  const torch::Tensor w = conv->weight;
  const torch::Tensor plane_weight =
      w.permute({2, 0, 1, 3, 4}).reshape({3 * w.size(0), w.size(1), 3, 3}).contiguous(at::MemoryFormat::ChannelsLast);
  // bf16 inference: the taps stay bf16 (the kernel reads them so), one full-resolution cast fewer.
  const torch::Tensor plane_view = PlaneView(volume);
  const torch::Tensor taps = PrecisionConv2d(InferenceInBf16(plane_view) ? plane_view.to(torch::kBFloat16) : plane_view,
                                             plane_weight, F::Conv2dFuncOptions().padding(1));
  return PlaneSoftmaxCpu(taps, volume.size(0), planes.DepthsTensor(volume.options().dtype(torch::kFloat32)), path);
}

// ---- Torch-op reference: NCDHW for the full 3x3x3 conv (LibTorch's Conv3d is fast in that layout: 17 ms
// against 137 ms channels-last at 384x512, and slow on a ChannelsLast3d input).
PlaneSoftmaxMaps PlaneSoftmaxTorchOps(const torch::Tensor& volume, const torch::nn::Conv3d& conv,
                                      const DepthPlanes& planes) {
  PlaneSoftmaxMaps out;
  out.probabilities = torch::softmax(ShufflePlaneLogits(PrecisionConv(conv, volume.contiguous())), 1);
  out.depth_m = ExpectedDepth(out.probabilities, planes.DepthsTensor(volume.options()));
  return out;
}

}  // namespace

// ---- The op.

PlaneSoftmaxMaps PlaneSoftmax(const torch::Tensor& volume, const torch::nn::Conv3d& conv, const DepthPlanes& planes) {
  const KernelPath path = PathWhere(InferenceKernelFits(volume, /*bf16=*/true));
  if (path == KernelPath::kTorchOps) return PlaneSoftmaxTorchOps(volume, conv, planes);
  return PlaneSoftmaxKernel(volume, conv, planes, path);
}

namespace testing {

PlaneSoftmaxMaps PlaneSoftmaxFromTaps(const torch::Tensor& plane_taps, int64_t batch, const torch::Tensor& plane_depths_m) {
  const KernelPath path = PathWhere(true) == KernelPath::kScalar ? KernelPath::kScalar : KernelPath::kVector;
  return PlaneSoftmaxCpu(plane_taps, batch, plane_depths_m, path);
}

}  // namespace testing

}  // namespace kernels
}  // namespace rayfusion
