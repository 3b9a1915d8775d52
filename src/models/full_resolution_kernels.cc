#include "models/full_resolution_kernels.h"

#include <ATen/Parallel.h>
#include <ATen/record_function.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "core/error.h"
#include "models/cpu_kernel_math.h"

namespace rayfusion {

namespace {

using cpu_math::AsFloat;
using cpu_math::ChannelsLastFloat;
using cpu_math::ExpNonPositive;

// max / min that keep a NaN from either side (as max_pool2d and softmax's max do), vectorisable.
inline __attribute__((always_inline)) float MaxOrNan(float a, float b) { return (b > a || b != b) ? b : a; }

torch::Tensor ContiguousFloat(const torch::Tensor& t) { return t.to(torch::kFloat32).contiguous(); }

struct PlaneSoftmaxProblem {
  const void* taps;     // B D x h x w x 48 (channels-last), float or raw bf16 bits (taps_bf16)
  bool taps_bf16;
  const float* planes;  // D
  float* probabilities;  // B x D x 4h x 4w
  float* depth;          // B x 1 x 4h x 4w
  float* max_probability;  // B x 1 x 4h x 4w
  int64_t D, h, w;
};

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
RAYFUSION_CPU_CLONES void PlaneSoftmaxRows(const PlaneSoftmaxProblem& pr, int64_t begin, int64_t end) {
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
        s[X] = ExpNonPositive(s[X] - mx[X]);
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

}  // namespace

PlaneSoftmax PlaneSoftmaxCpu(const torch::Tensor& taps_in, int64_t batch, const torch::Tensor& plane_depths_m) {
  const int64_t D = plane_depths_m.numel();
  RAYFUSION_CHECK(taps_in.device().is_cpu() && taps_in.dim() == 4 && taps_in.size(1) == 48 && batch > 0 && D > 0 &&
                      taps_in.size(0) == batch * D,
                  "plane softmax kernel: taps must be a CPU (", batch, " x ", D, ") x 48 x h x w map, got ",
                  taps_in.sizes());
  const std::vector<c10::IValue> profiled_inputs = {taps_in};
  RECORD_FUNCTION("rayfusion::plane_softmax", profiled_inputs);
  // bf16 taps (bf16 inference: the regression conv's own output) are read as they are, not cast first.
  const bool bf16 = taps_in.scalar_type() == torch::kBFloat16;
  const torch::Tensor taps = bf16 ? taps_in.contiguous(at::MemoryFormat::ChannelsLast) : ChannelsLastFloat(taps_in);
  const torch::Tensor planes = ContiguousFloat(plane_depths_m.cpu()).view({-1});
  const int64_t B = batch, h = taps.size(2), w = taps.size(3);
  const auto options = taps.options().dtype(torch::kFloat32).memory_format(at::MemoryFormat::Contiguous);
  PlaneSoftmax out{torch::empty({B, D, 4 * h, 4 * w}, options), torch::empty({B, 1, 4 * h, 4 * w}, options),
                   torch::empty({B, 1, 4 * h, 4 * w}, options)};
  const PlaneSoftmaxProblem problem{taps.data_ptr(),
                                    bf16,
                                    planes.data_ptr<float>(),
                                    out.probabilities.data_ptr<float>(),
                                    out.depth_m.data_ptr<float>(),
                                    out.max_probability.data_ptr<float>(),
                                    D,
                                    h,
                                    w};
  at::parallel_for(0, B * 4 * h, 8, [&](int64_t begin, int64_t end) { PlaneSoftmaxRows(problem, begin, end); });
  return out;
}

torch::Tensor SparseVolumeUnshuffleCpu(const torch::Tensor& sparse_depth_m, double depth_min_m, double step_m,
                                       int64_t num_planes) {
  RAYFUSION_CHECK(sparse_depth_m.device().is_cpu() && sparse_depth_m.dim() == 4 && sparse_depth_m.size(1) == 1 &&
                      sparse_depth_m.size(2) % 4 == 0 && sparse_depth_m.size(3) % 4 == 0 && num_planes > 0,
                  "sparse volume kernel: expected a CPU B x 1 x H x W map with H and W multiples of 4, got ",
                  sparse_depth_m.sizes());
  const std::vector<c10::IValue> profiled_inputs = {sparse_depth_m};
  RECORD_FUNCTION("rayfusion::sparse_volume_unshuffle", profiled_inputs);
  const torch::Tensor sparse = ContiguousFloat(sparse_depth_m);
  const int64_t B = sparse.size(0), H = sparse.size(2), W = sparse.size(3), h = H / 4, w = W / 4, D = num_planes;
  // Channels-last, the layout the U-Net reads (an NCDHW volume cost it a 25 MB copy at 384 x 512).
  // (torch::zeros drops a memory format given in its options.)
  torch::Tensor volume =
      torch::empty({B, 32, D, h, w}, sparse.options().memory_format(at::MemoryFormat::ChannelsLast3d)).zero_();
  const float* s = sparse.data_ptr<float>();
  float* v = volume.data_ptr<float>();
  // As the torch ops, in float: (depth - d_min) / step, rounded half to even, clamped to the planes.
  const float d_min = static_cast<float>(depth_min_m), step = static_cast<float>(step_m);
  const float last = static_cast<float>(D - 1);
  at::parallel_for(0, B * H, 16, [&](int64_t begin, int64_t end) {
    for (int64_t row = begin; row < end; ++row) {
      const int64_t b = row / H, Y = row % H;
      for (int64_t X = 0; X < W; ++X) {
        const float depth = s[row * W + X];
        if (!(depth > 0.0f)) continue;
        const float coordinate = (depth - d_min) / step;
        const float index = std::min(std::max(std::nearbyint(coordinate), 0.0f), last);
        const float residual = std::min(std::max(coordinate - index, -0.5f), 0.5f);
        const int64_t k = (Y % 4) * 4 + X % 4, d = static_cast<int64_t>(index);
        float* voxel = v + (((b * D + d) * h + Y / 4) * w + X / 4) * 32;
        voxel[k] = 1.0f;
        voxel[16 + k] = residual;
      }
    }
  });
  return volume;
}

}  // namespace rayfusion
