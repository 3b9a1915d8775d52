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
  const float* guidance;    // B x H x W x 24 (channels-last)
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

// A bilinear tap of an H x W image with zeros outside, as grid_sample's (align_corners): its top-left
// corner and fractions.
struct BilinearTap {
  int64_t x0 = 0, y0 = 0;
  float tx = 0.0f, ty = 0.0f;
  bool any = false;  // some corner inside the image
};
// The four corner values (0 outside): v00 = (x0, y0), v01 = (x0 + 1, y0), v10 = (x0, y0 + 1), v11.
inline void TapCorners(const BilinearTap& t, const float* image, int64_t H, int64_t W, float v[4]) {
  const bool left = t.x0 >= 0, right = t.x0 + 1 < W, top = t.y0 >= 0, bottom = t.y0 + 1 < H;
  const float* r0 = image + t.y0 * W;
  const float* r1 = r0 + W;
  v[0] = top && left ? r0[t.x0] : 0.0f;
  v[1] = top && right ? r0[t.x0 + 1] : 0.0f;
  v[2] = bottom && left ? r1[t.x0] : 0.0f;
  v[3] = bottom && right ? r1[t.x0 + 1] : 0.0f;
}
// Adds g times each corner's weight to the corners inside the image.
inline void ScatterTap(const BilinearTap& t, float g, float* image_grad, int64_t H, int64_t W) {
  const bool left = t.x0 >= 0, right = t.x0 + 1 < W, top = t.y0 >= 0, bottom = t.y0 + 1 < H;
  float* r0 = image_grad + t.y0 * W;
  float* r1 = r0 + W;
  if (top && left) r0[t.x0] += g * (1.0f - t.tx) * (1.0f - t.ty);
  if (top && right) r0[t.x0 + 1] += g * t.tx * (1.0f - t.ty);
  if (bottom && left) r1[t.x0] += g * (1.0f - t.tx) * t.ty;
  if (bottom && right) r1[t.x0 + 1] += g * t.tx * t.ty;
}

// The tap at (px, py); a position far outside (or NaN) touches no corner (any = false).
inline __attribute__((always_inline)) BilinearTap LocateTap(float px, float py, int64_t H, int64_t W) {
  BilinearTap tap;
  tap.any = px > -1.0f && px < static_cast<float>(W) && py > -1.0f && py < static_cast<float>(H);
  if (tap.any) {
    const float fx = std::floor(px), fy = std::floor(py);
    tap.x0 = static_cast<int64_t>(fx);
    tap.y0 = static_cast<int64_t>(fy);
    tap.tx = px - fx;
    tap.ty = py - fy;
  }
  return tap;
}
// The image's bilinear value at the tap (0 outside).
inline __attribute__((always_inline)) float TapValue(const BilinearTap& tap, const float* image, int64_t H, int64_t W) {
  if (!tap.any) return 0.0f;
  float v[4];
  TapCorners(tap, image, H, W, v);
  return (1.0f - tap.ty) * ((1.0f - tap.tx) * v[0] + tap.tx * v[1]) + tap.ty * ((1.0f - tap.tx) * v[2] + tap.tx * v[3]);
}

// One pixel's TGASS forward: positions, sampled confidences c, tanh t and the unnormalised weights u.
struct PixelAffinity {
  float px[8], py[8], c[8], t[8], u[8];
  BilinearTap tap[8];
  float abs_sum = 0.0f;
};
// Three loops over the 8 neighbours, so that the first and last vectorise (8 lanes) and only the
// confidence's gathers stay scalar. The backward recomputes the forward with it; AffinityRows computes
// the same values in the same order, vectorised over pixels instead.
inline __attribute__((always_inline)) void AffinityAt(const float* g, const float* conf, int64_t x, int64_t y,
                                                      int64_t H, int64_t W, float inv_norm, PixelAffinity& a) {
  for (int k = 0; k < 8; ++k) {
    a.py[k] = static_cast<float>(y + kNeighbourDy[k]) + g[2 * k];
    a.px[k] = static_cast<float>(x + kNeighbourDx[k]) + g[2 * k + 1];
    a.t[k] = Tanh(g[16 + k]);
  }
  for (int k = 0; k < 8; ++k) {
    a.tap[k] = LocateTap(a.px[k], a.py[k], H, W);
    a.c[k] = TapValue(a.tap[k], conf, H, W);
  }
  float abs_sum = 0.0f;
  for (int k = 0; k < 8; ++k) {
    a.u[k] = a.t[k] * inv_norm * a.c[k];
    abs_sum += a.u[k] < 0.0f ? -a.u[k] : a.u[k];
  }
  a.abs_sum = abs_sum;
}

// Rows [begin, end) of the flattened B x H rows, kAffinityChunk pixels of a row at a time: AffinityAt's
// arithmetic in the same order (the backward recomputes it so), laid out neighbour-major so that the
// positions, the tanh, the normalisation and the planar stores vectorise over the pixels; only the
// confidence's taps stay scalar. Per pixel with 8-lane vectors over the neighbours it took ~15 ms at
// 384 x 512.
constexpr int64_t kAffinityChunk = 16;
RAYFUSION_CPU_CLONES void AffinityRows(const AffinityProblem& pr, int64_t begin, int64_t end) {
  const int64_t H = pr.H, W = pr.W, HW = H * W, L = kAffinityChunk;
  alignas(64) float px[8][kAffinityChunk], py[8][kAffinityChunk], u[8][kAffinityChunk];
  alignas(64) float norm[kAffinityChunk], sum[kAffinityChunk];
  for (int64_t row = begin; row < end; ++row) {
    const int64_t b = row / H, y = row % H;
    const float* conf = pr.confidence + b * HW;
    for (int64_t x0 = 0; x0 < W; x0 += L) {
      const int64_t n = std::min(L, W - x0), pixel0 = y * W + x0;
      const float* g = pr.guidance + (b * HW + pixel0) * 24;
      for (int k = 0; k < 8; ++k) {
        for (int64_t l = 0; l < n; ++l) {
          py[k][l] = static_cast<float>(y + kNeighbourDy[k]) + g[l * 24 + 2 * k];
          px[k][l] = static_cast<float>(x0 + l + kNeighbourDx[k]) + g[l * 24 + 2 * k + 1];
          u[k][l] = Tanh(g[l * 24 + 16 + k]) * pr.inv_norm;
        }
        for (int64_t l = 0; l < n; ++l) u[k][l] *= TapValue(LocateTap(px[k][l], py[k][l], H, W), conf, H, W);
      }
      for (int64_t l = 0; l < n; ++l) {
        float abs_sum = 0.0f;
        for (int k = 0; k < 8; ++k) abs_sum += u[k][l] < 0.0f ? -u[k][l] : u[k][l];
        norm[l] = abs_sum < 1.0f ? 1.0f : abs_sum;  // NaN stays NaN, as clamp_min's
        sum[l] = 0.0f;
      }
      for (int k = 0; k < 8; ++k) {
        float* wk = pr.weights + (b * 9 + k) * HW + pixel0;
        float* pxk = pr.pos_x + (b * 8 + k) * HW + pixel0;
        float* pyk = pr.pos_y + (b * 8 + k) * HW + pixel0;
        for (int64_t l = 0; l < n; ++l) {
          const float w = u[k][l] / norm[l];
          wk[l] = w;
          pxk[l] = px[k][l];
          pyk[l] = py[k][l];
          sum[l] += w;
        }
      }
      float* centre = pr.weights + (b * 9 + 8) * HW + pixel0;
      for (int64_t l = 0; l < n; ++l) centre[l] = 1.0f - sum[l];
    }
  }
}

struct AffinityGradProblem {
  AffinityProblem fwd;      // weights / pos unused
  const float* grad_weights;  // B x 9 x H x W, or null
  const float* grad_pos_x;    // B x 8 x H x W, or null
  const float* grad_pos_y;
  float* grad_guidance;       // B x H x W x 24 (channels-last)
};

// Backward of AffinityRows for rows [begin, end), recomputing each pixel's forward: the guidance gradient
// in place, the confidence's (its taps land on arbitrary pixels) into `grad_confidence` (one buffer per
// thread) and the gradient of 1 / (8 gamma + 1e-8)'s denominator, summed into *grad_denominator.
RAYFUSION_CPU_CLONES void AffinityRowsBackward(const AffinityGradProblem& g, float* grad_confidence, double* grad_denominator,
                          int64_t begin, int64_t end) {
  const AffinityProblem& pr = g.fwd;
  const int64_t H = pr.H, W = pr.W, HW = H * W;
  PixelAffinity a;
  double g_denominator = 0.0;
  for (int64_t row = begin; row < end; ++row) {
    const int64_t b = row / H, y = row % H;
    const float* conf = pr.confidence + b * HW;
    float* conf_grad = grad_confidence + b * HW;
    for (int64_t x = 0; x < W; ++x) {
      const int64_t pixel = y * W + x;
      const float* guide = pr.guidance + (b * HW + pixel) * 24;
      float* guide_grad = g.grad_guidance + (b * HW + pixel) * 24;
      AffinityAt(guide, conf, x, y, H, W, pr.inv_norm, a);
      // centre = 1 - sum_k w_k: each weight's gradient less the centre's.
      float gw[8];
      const float g_centre = g.grad_weights ? g.grad_weights[(b * 9 + 8) * HW + pixel] : 0.0f;
      for (int k = 0; k < 8; ++k) gw[k] = (g.grad_weights ? g.grad_weights[(b * 9 + k) * HW + pixel] : 0.0f) - g_centre;
      // w_k = u_k / n, n = max(sum |u|, 1) (clamp_min passes the gradient at sum |u| = 1 too).
      const bool normalised = a.abs_sum >= 1.0f;
      const float n = normalised ? a.abs_sum : 1.0f;
      float dot = 0.0f;
      for (int k = 0; k < 8; ++k) dot += gw[k] * a.u[k];
      for (int k = 0; k < 8; ++k) {
        const float sign = a.u[k] > 0.0f ? 1.0f : (a.u[k] < 0.0f ? -1.0f : 0.0f);
        const float g_u = gw[k] / n - (normalised ? sign * dot / (n * n) : 0.0f);
        // u = (t / denominator) * c.
        const float g_q = g_u * a.c[k];
        guide_grad[16 + k] = g_q * pr.inv_norm * (1.0f - a.t[k] * a.t[k]);
        g_denominator -= static_cast<double>(g_q) * a.t[k] * pr.inv_norm * pr.inv_norm;
        const float g_c = g_u * a.t[k] * pr.inv_norm;
        float g_px = g.grad_pos_x ? g.grad_pos_x[(b * 8 + k) * HW + pixel] : 0.0f;
        float g_py = g.grad_pos_y ? g.grad_pos_y[(b * 8 + k) * HW + pixel] : 0.0f;
        if (a.tap[k].any && g_c != 0.0f) {
          float v[4];
          TapCorners(a.tap[k], conf, H, W, v);
          const float tx = a.tap[k].tx, ty = a.tap[k].ty;
          g_px += g_c * ((1.0f - ty) * (v[1] - v[0]) + ty * (v[3] - v[2]));
          g_py += g_c * ((1.0f - tx) * (v[2] - v[0]) + tx * (v[3] - v[1]));
          ScatterTap(a.tap[k], g_c, conf_grad, H, W);
        }
        guide_grad[2 * k] = g_py;
        guide_grad[2 * k + 1] = g_px;
      }
    }
  }
  *grad_denominator += g_denominator;
}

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

namespace {

void CheckGuidance(const char* what, const torch::Tensor& guidance, const torch::Tensor& confidence) {
  RAYFUSION_CHECK(guidance.device().is_cpu() && guidance.dim() == 4 && guidance.size(1) == 24,
                  what, ": guidance must be a CPU B x 24 x H x W map, got ", guidance.sizes());
  CheckDepthMap(what, "confidence", confidence, guidance);
}

// As the torch ops: gamma * 8 + 1e-8 in float, then divided by.
float AffinityDenominator(double gamma) { return static_cast<float>(gamma) * 8.0f + 1e-8f; }

}  // namespace

NLSPNAffinities NLSPNAffinitiesCpu(const torch::Tensor& guidance_in, const torch::Tensor& confidence_in, double gamma) {
  CheckGuidance("NLSPN affinity kernel", guidance_in, confidence_in);
  const std::vector<c10::IValue> profiled_inputs = {guidance_in};
  RECORD_FUNCTION("rayfusion::nlspn_affinities", profiled_inputs);
  const torch::Tensor guidance = ChannelsLastFloat(guidance_in), confidence = ContiguousFloat(confidence_in);
  const int64_t B = guidance.size(0), H = guidance.size(2), W = guidance.size(3);
  const auto options = guidance.options().memory_format(at::MemoryFormat::Contiguous);
  NLSPNAffinities out{torch::empty({B, 9, H, W}, options), torch::empty({B, 8, H, W}, options),
                      torch::empty({B, 8, H, W}, options)};
  const AffinityProblem problem{guidance.data_ptr<float>(), confidence.data_ptr<float>(), out.weights.data_ptr<float>(),
                                out.pos_x.data_ptr<float>(), out.pos_y.data_ptr<float>(), H, W,
                                1.0f / AffinityDenominator(gamma)};
  at::parallel_for(0, B * H, 4, [&](int64_t begin, int64_t end) { AffinityRows(problem, begin, end); });
  return out;
}

NLSPNAffinityGrads NLSPNAffinitiesBackwardCpu(const torch::Tensor& guidance_in, const torch::Tensor& confidence_in,
                                              double gamma, const torch::Tensor& grad_weights_in,
                                              const torch::Tensor& grad_pos_x_in, const torch::Tensor& grad_pos_y_in) {
  CheckGuidance("NLSPN affinity backward kernel", guidance_in, confidence_in);
  const std::vector<c10::IValue> profiled_inputs = {guidance_in};
  RECORD_FUNCTION("rayfusion::nlspn_affinities_backward", profiled_inputs);
  const torch::Tensor guidance = ChannelsLastFloat(guidance_in), confidence = ContiguousFloat(confidence_in);
  const int64_t B = guidance.size(0), H = guidance.size(2), W = guidance.size(3), N = B * H * W;
  auto optional = [&](const torch::Tensor& t, int64_t channels, const char* name) {
    if (!t.defined()) return t;
    RAYFUSION_CHECK(t.dim() == 4 && t.size(0) == B && t.size(1) == channels && t.size(2) == H && t.size(3) == W,
                    "NLSPN affinity backward kernel: ", name, " gradient must be ", B, " x ", channels, " x ", H, " x ",
                    W, ", got ", t.sizes());
    return ContiguousFloat(t);
  };
  const torch::Tensor grad_weights = optional(grad_weights_in, 9, "weights");
  const torch::Tensor grad_pos_x = optional(grad_pos_x_in, 8, "pos_x"), grad_pos_y = optional(grad_pos_y_in, 8, "pos_y");
  NLSPNAffinityGrads grads;
  grads.guidance = torch::empty_like(guidance);  // channels-last, as guidance
  const int threads = std::max(1, at::get_num_threads());
  torch::Tensor conf_grads = torch::zeros({threads, N}, confidence.options());
  std::vector<double> denominator_grads(static_cast<size_t>(threads), 0.0);
  const float inv_norm = 1.0f / AffinityDenominator(gamma);
  const AffinityGradProblem problem{
      {guidance.data_ptr<float>(), confidence.data_ptr<float>(), nullptr, nullptr, nullptr, H, W, inv_norm},
      grad_weights.defined() ? grad_weights.data_ptr<float>() : nullptr,
      grad_pos_x.defined() ? grad_pos_x.data_ptr<float>() : nullptr,
      grad_pos_y.defined() ? grad_pos_y.data_ptr<float>() : nullptr, grads.guidance.data_ptr<float>()};
  float* cg = conf_grads.data_ptr<float>();
  at::parallel_for(0, B * H, 4, [&](int64_t begin, int64_t end) {
    const int tid = at::get_thread_num();
    RAYFUSION_CHECK(tid >= 0 && tid < threads, "NLSPN affinity backward kernel: thread ", tid, " of ", threads);
    AffinityRowsBackward(problem, cg + tid * N, &denominator_grads[static_cast<size_t>(tid)], begin, end);
  });
  grads.confidence = conf_grads.sum(0).view({B, 1, H, W});
  double denominator = 0.0;
  for (double d : denominator_grads) denominator += d;
  grads.gamma = 8.0 * denominator;  // d(8 gamma + 1e-8) / d gamma
  return grads;
}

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
