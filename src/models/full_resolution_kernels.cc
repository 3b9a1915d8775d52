#include "models/full_resolution_kernels.h"

#include <ATen/Parallel.h>
#include <ATen/record_function.h>

#include <algorithm>
#include <limits>
#include <vector>

#include "core/error.h"
#include "models/cpu_kernel_math.h"

namespace rayfusion {

namespace {

using cpu_math::ExpNonPositive;
using cpu_math::Tanh;

// max / min that keep a NaN from either side (as max_pool2d and softmax's max do), vectorisable.
inline __attribute__((always_inline)) float MaxOrNan(float a, float b) { return (b > a || b != b) ? b : a; }
inline __attribute__((always_inline)) float MinOrNan(float a, float b) { return (b < a || b != b) ? b : a; }

torch::Tensor ContiguousFloat(const torch::Tensor& t) { return t.to(torch::kFloat32).contiguous(); }

void CheckDepthMap(const char* what, const char* name, const torch::Tensor& t, const torch::Tensor& like) {
  RAYFUSION_CHECK(t.device().is_cpu() && t.dim() == 4 && t.size(1) == 1 && t.size(0) == like.size(0) &&
                      t.size(2) == like.size(2) && t.size(3) == like.size(3),
                  what, ": ", name, " must be a CPU B x 1 x H x W map matching ", like.sizes(), ", got ", t.sizes());
}

// Output rows [begin, end) of the flattened B x H rows. hi / lo: a row buffer with r cells of padding on
// each side, which the column pass fills with the window column's max / min (+-inf past the border, as
// the pooling's padding).
RAYFUSION_CPU_CLONES void SupportBoundRows(const float* coarse, const float* sparse, int64_t H, int64_t W, int64_t r,
                                           float* lower, float* upper, int64_t begin, int64_t end) {
  const float inf = std::numeric_limits<float>::infinity();
  std::vector<float> hi_row(static_cast<size_t>(W + 2 * r)), lo_row(static_cast<size_t>(W + 2 * r));
  float* __restrict__ hi = hi_row.data();
  float* __restrict__ lo = lo_row.data();
  for (int64_t row = begin; row < end; ++row) {
    const int64_t b = row / H, y = row % H;
    std::fill(hi, hi + W + 2 * r, -inf);
    std::fill(lo, lo + W + 2 * r, inf);
    for (int64_t yy = std::max<int64_t>(0, y - r); yy <= std::min<int64_t>(H - 1, y + r); ++yy) {
      const float* __restrict__ c = coarse + (b * H + yy) * W;
      const float* __restrict__ s = sparse + (b * H + yy) * W;
      float* __restrict__ h = hi + r;
      float* __restrict__ l = lo + r;
      for (int64_t x = 0; x < W; ++x) {
        const bool valid = s[x] > 0.0f;
        h[x] = MaxOrNan(h[x], valid ? MaxOrNan(c[x], s[x]) : c[x]);
        l[x] = MinOrNan(l[x], valid ? MinOrNan(c[x], s[x]) : c[x]);
      }
    }
    float* __restrict__ up = upper + row * W;
    float* __restrict__ down = lower + row * W;
    std::copy(hi, hi + W, up);
    std::copy(lo, lo + W, down);
    for (int64_t k = 1; k <= 2 * r; ++k) {
      for (int64_t x = 0; x < W; ++x) {
        up[x] = MaxOrNan(up[x], hi[x + k]);
        down[x] = MinOrNan(down[x], lo[x + k]);
      }
    }
  }
}

struct AffinityProblem {
  const float* guidance;    // B x 24 x H x W
  const float* confidence;  // B x 1 x H x W
  float* weights;           // B x 9 x H x W
  float* pos_x;             // B x 8 x H x W
  float* pos_y;
  int64_t H, W;
  float inv_norm;  // 1 / (8 gamma + 1e-8)
};

// The 3 x 3 grid around a pixel without its centre, in NLSPNImpl::forward's order.
constexpr int kNeighbourDy[8] = {-1, -1, -1, 0, 0, 1, 1, 1};
constexpr int kNeighbourDx[8] = {-1, 0, 1, -1, 1, -1, 0, 1};

// Rows [begin, end) of the flattened B x H rows, one neighbour at a time along the row.
RAYFUSION_CPU_CLONES void AffinityRows(const AffinityProblem& pr, int64_t begin, int64_t end) {
  const int64_t H = pr.H, W = pr.W, HW = H * W;
  std::vector<float> abs_row(static_cast<size_t>(W)), sum_row(static_cast<size_t>(W));
  float* __restrict__ abs_sum = abs_row.data();
  float* __restrict__ sum = sum_row.data();
  for (int64_t row = begin; row < end; ++row) {
    const int64_t b = row / H, y = row % H;
    const float* __restrict__ conf = pr.confidence + b * HW;
    std::fill(abs_sum, abs_sum + W, 0.0f);
    for (int k = 0; k < 8; ++k) {
      const float* __restrict__ dy = pr.guidance + (b * 24 + 2 * k) * HW + y * W;
      const float* __restrict__ dx = dy + HW;
      const float* __restrict__ raw = pr.guidance + (b * 24 + 16 + k) * HW + y * W;
      float* __restrict__ px_out = pr.pos_x + (b * 8 + k) * HW + y * W;
      float* __restrict__ py_out = pr.pos_y + (b * 8 + k) * HW + y * W;
      float* __restrict__ a_out = pr.weights + (b * 9 + k) * HW + y * W;
      const float base_y = static_cast<float>(y + kNeighbourDy[k]);
      for (int64_t x = 0; x < W; ++x) {
        const float py = base_y + dy[x];
        const float px = static_cast<float>(x + kNeighbourDx[k]) + dx[x];
        px_out[x] = px;
        py_out[x] = py;
        // Bilinear with zeros outside the image; a position far outside (or NaN) reads 0.
        float c = 0.0f;
        if (px > -1.0f && px < static_cast<float>(W) && py > -1.0f && py < static_cast<float>(H)) {
          const float fx = std::floor(px), fy = std::floor(py);
          const int64_t x0 = static_cast<int64_t>(fx), y0 = static_cast<int64_t>(fy);
          const float tx = px - fx, ty = py - fy;
          const bool left = x0 >= 0, right = x0 + 1 < W, top = y0 >= 0, bottom = y0 + 1 < H;
          const float* r0 = conf + y0 * W;
          const float* r1 = r0 + W;
          if (top && left) c += (1.0f - tx) * (1.0f - ty) * r0[x0];
          if (top && right) c += tx * (1.0f - ty) * r0[x0 + 1];
          if (bottom && left) c += (1.0f - tx) * ty * r1[x0];
          if (bottom && right) c += tx * ty * r1[x0 + 1];
        }
        const float a = Tanh(raw[x]) * pr.inv_norm * c;
        a_out[x] = a;
        abs_sum[x] += a < 0.0f ? -a : a;
      }
    }
    std::fill(sum, sum + W, 0.0f);
    for (int k = 0; k < 8; ++k) {
      float* __restrict__ a = pr.weights + (b * 9 + k) * HW + y * W;
      for (int64_t x = 0; x < W; ++x) {
        const float norm = abs_sum[x] < 1.0f ? 1.0f : abs_sum[x];  // NaN stays NaN, as clamp_min's
        a[x] /= norm;
        sum[x] += a[x];
      }
    }
    float* __restrict__ centre = pr.weights + (b * 9 + 8) * HW + y * W;
    for (int64_t x = 0; x < W; ++x) centre[x] = 1.0f - sum[x];
  }
}

struct PlaneSoftmaxProblem {
  const float* logits;  // B x 16 x D x h x w
  const float* planes;  // D
  float* probabilities;  // B x D x 4h x 4w
  float* depth;          // B x 1 x 4h x 4w
  int64_t D, h, w;
};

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
    // Sub-pixel (i, j) of quarter pixel (y, x) is logit channel 4 i + j (ShufflePlaneLogits).
    for (int64_t d = 0; d < D; ++d) {
      for (int64_t j = 0; j < 4; ++j) {
        const float* __restrict__ src = pr.logits + (((b * 16 + 4 * i + j) * D + d) * h + y) * w;
        float* __restrict__ dst = scores + d * W + j;
        for (int64_t x = 0; x < w; ++x) dst[4 * x] = src[x];
      }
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
    for (int64_t X = 0; X < W; ++X) sum[X] = 1.0f / sum[X];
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

LocalSupportBounds LocalSupportBoundsCpu(const torch::Tensor& coarse_m, const torch::Tensor& sparse_depth_m,
                                         int64_t window_px) {
  RAYFUSION_CHECK(window_px > 0 && window_px % 2 == 1, "support window of ", window_px, " px: must be odd and > 0");
  CheckDepthMap("support bounds kernel", "coarse depth", coarse_m, coarse_m);
  CheckDepthMap("support bounds kernel", "sparse depth", sparse_depth_m, coarse_m);
  const std::vector<c10::IValue> profiled_inputs = {coarse_m};
  RECORD_FUNCTION("rayfusion::local_support_bounds", profiled_inputs);
  const torch::Tensor coarse = ContiguousFloat(coarse_m), sparse = ContiguousFloat(sparse_depth_m);
  const int64_t B = coarse.size(0), H = coarse.size(2), W = coarse.size(3);
  LocalSupportBounds bounds{torch::empty_like(coarse), torch::empty_like(coarse)};
  const float* c = coarse.data_ptr<float>();
  const float* s = sparse.data_ptr<float>();
  float* lower = bounds.lower_m.data_ptr<float>();
  float* upper = bounds.upper_m.data_ptr<float>();
  at::parallel_for(0, B * H, 8, [&](int64_t begin, int64_t end) {
    SupportBoundRows(c, s, H, W, window_px / 2, lower, upper, begin, end);
  });
  return bounds;
}

NLSPNAffinities NLSPNAffinitiesCpu(const torch::Tensor& guidance_in, const torch::Tensor& confidence_in, double gamma) {
  RAYFUSION_CHECK(guidance_in.device().is_cpu() && guidance_in.dim() == 4 && guidance_in.size(1) == 24,
                  "NLSPN affinity kernel: guidance must be a CPU B x 24 x H x W map, got ", guidance_in.sizes());
  CheckDepthMap("NLSPN affinity kernel", "confidence", confidence_in, guidance_in);
  const std::vector<c10::IValue> profiled_inputs = {guidance_in};
  RECORD_FUNCTION("rayfusion::nlspn_affinities", profiled_inputs);
  const torch::Tensor guidance = ContiguousFloat(guidance_in), confidence = ContiguousFloat(confidence_in);
  const int64_t B = guidance.size(0), H = guidance.size(2), W = guidance.size(3);
  const auto options = guidance.options();
  NLSPNAffinities out{torch::empty({B, 9, H, W}, options), torch::empty({B, 8, H, W}, options),
                      torch::empty({B, 8, H, W}, options)};
  // As the torch ops: gamma * 8 + 1e-8 in float, then divided by.
  const float norm = static_cast<float>(gamma) * 8.0f + 1e-8f;
  const AffinityProblem problem{guidance.data_ptr<float>(), confidence.data_ptr<float>(), out.weights.data_ptr<float>(),
                                out.pos_x.data_ptr<float>(), out.pos_y.data_ptr<float>(), H, W, 1.0f / norm};
  at::parallel_for(0, B * H, 4, [&](int64_t begin, int64_t end) { AffinityRows(problem, begin, end); });
  return out;
}

PlaneSoftmax PlaneSoftmaxCpu(const torch::Tensor& logits_in, const torch::Tensor& plane_depths_m) {
  RAYFUSION_CHECK(logits_in.device().is_cpu() && logits_in.dim() == 5 && logits_in.size(1) == 16 &&
                      logits_in.size(2) == plane_depths_m.numel(),
                  "plane softmax kernel: logits must be a CPU B x 16 x D x h x w volume with D = ",
                  plane_depths_m.numel(), ", got ", logits_in.sizes());
  const std::vector<c10::IValue> profiled_inputs = {logits_in};
  RECORD_FUNCTION("rayfusion::plane_softmax", profiled_inputs);
  const torch::Tensor logits = ContiguousFloat(logits_in);
  const torch::Tensor planes = ContiguousFloat(plane_depths_m.cpu()).view({-1});
  const int64_t B = logits.size(0), D = logits.size(2), h = logits.size(3), w = logits.size(4);
  const auto options = logits.options();
  PlaneSoftmax out{torch::empty({B, D, 4 * h, 4 * w}, options), torch::empty({B, 1, 4 * h, 4 * w}, options)};
  const PlaneSoftmaxProblem problem{logits.data_ptr<float>(), planes.data_ptr<float>(),
                                    out.probabilities.data_ptr<float>(), out.depth_m.data_ptr<float>(), D, h, w};
  at::parallel_for(0, B * 4 * h, 8, [&](int64_t begin, int64_t end) { PlaneSoftmaxRows(problem, begin, end); });
  return out;
}

}  // namespace rayfusion
