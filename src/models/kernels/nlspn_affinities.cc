// NLSPN's TGASS affinities (nlspn.h NlspnAffinities) and the support window's bounds (LocalSupportBounds)
// on the CPU: one pass per map instead of the torch ops' ~15 full-resolution temporaries and sampling grid.
#include <ATen/Parallel.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "core/error.h"
#include "models/kernels/kernel_path.h"
#include "models/kernels/nlspn.h"
#include "models/kernels/tensor_access.h"
#include "models/kernels/vec.h"

namespace rayfusion {
namespace kernels {

namespace {

namespace F = torch::nn::functional;
using math::MaxOrNan;
using math::MinOrNan;
using torch::indexing::Slice;

// ---- Problem.

struct AffinityProblem {
  const float* guidance;    // B x H x W x 24 (channels-last)
  const float* confidence;  // B x 1 x H x W
  float* weights;           // B x 9 x H x W
  float* pos_x;             // B x 8 x H x W
  float* pos_y;
  int64_t H, W;
  float inv_norm;  // 1 / (8 gamma + 1e-8)
};

// The backward's: the guidance gradient in place, the confidence's (its taps land on arbitrary pixels) into
// one buffer per thread and the gradient of 1 / (8 gamma + 1e-8)'s denominator.
struct AffinityGradProblem {
  AffinityProblem fwd;        // weights / pos unused
  const float* grad_weights;  // B x 9 x H x W, or null
  const float* grad_pos_x;    // B x 8 x H x W, or null
  const float* grad_pos_y;
  float* grad_guidance;  // B x H x W x 24 (channels-last)
};

// ---- Scalar loop.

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
// confidence's gathers stay scalar. The scalar loop and the backward compute each pixel with it; the vector
// loop computes the same values in the same order, vectorised over pixels instead.
inline __attribute__((always_inline)) void AffinityAt(const float* g, const float* conf, int64_t x, int64_t y,
                                                      int64_t H, int64_t W, float inv_norm, PixelAffinity& a) {
  for (int k = 0; k < 8; ++k) {
    a.py[k] = static_cast<float>(y + kNlspnDy[k]) + g[2 * k];
    a.px[k] = static_cast<float>(x + kNlspnDx[k]) + g[2 * k + 1];
    a.t[k] = math::Tanh(g[16 + k]);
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

// Rows [begin, end) of the flattened B x H rows, one pixel at a time.
RAYFUSION_SCALAR_LOOP void AffinityPixels(const AffinityProblem& pr, int64_t begin, int64_t end) {
  const int64_t H = pr.H, W = pr.W, HW = H * W;
  PixelAffinity a;
  for (int64_t row = begin; row < end; ++row) {
    const int64_t b = row / H, y = row % H;
    for (int64_t x = 0; x < W; ++x) {
      const int64_t pixel = y * W + x;
      AffinityAt(pr.guidance + (b * HW + pixel) * 24, pr.confidence + b * HW, x, y, H, W, pr.inv_norm, a);
      const float norm = a.abs_sum < 1.0f ? 1.0f : a.abs_sum;  // NaN stays NaN, as clamp_min's
      float sum = 0.0f;
      for (int k = 0; k < 8; ++k) {
        const float w = a.u[k] / norm;
        pr.weights[(b * 9 + k) * HW + pixel] = w;
        pr.pos_x[(b * 8 + k) * HW + pixel] = a.px[k];
        pr.pos_y[(b * 8 + k) * HW + pixel] = a.py[k];
        sum += w;
      }
      pr.weights[(b * 9 + 8) * HW + pixel] = 1.0f - sum;
    }
  }
}

// The backward of one pixel, recomputing its forward: the guidance gradient, the confidence's into
// conf_grad and the denominator's, added to *g_denominator.
inline __attribute__((always_inline)) void AffinityPixelBackward(const AffinityGradProblem& g, int64_t b, int64_t x,
                                                                 int64_t y, float* conf_grad, double* g_denominator) {
  const AffinityProblem& pr = g.fwd;
  const int64_t H = pr.H, W = pr.W, HW = H * W, pixel = y * W + x;
  const float* conf = pr.confidence + b * HW;
  float* guide_grad = g.grad_guidance + (b * HW + pixel) * 24;
  PixelAffinity a;
  AffinityAt(pr.guidance + (b * HW + pixel) * 24, conf, x, y, H, W, pr.inv_norm, a);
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
    *g_denominator -= static_cast<double>(g_q) * a.t[k] * pr.inv_norm * pr.inv_norm;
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

// Rows [begin, end) of the backward; the denominator's gradient summed into *grad_denominator.
inline __attribute__((always_inline)) void AffinityRowsBackwardLoop(const AffinityGradProblem& g, float* grad_confidence,
                                                                    double* grad_denominator, int64_t begin, int64_t end) {
  const int64_t H = g.fwd.H, W = g.fwd.W;
  double g_denominator = 0.0;
  for (int64_t row = begin; row < end; ++row) {
    const int64_t b = row / H, y = row % H;
    for (int64_t x = 0; x < W; ++x) AffinityPixelBackward(g, b, x, y, grad_confidence + b * H * W, &g_denominator);
  }
  *grad_denominator += g_denominator;
}

RAYFUSION_SCALAR_LOOP void AffinityRowsBackwardScalar(const AffinityGradProblem& g, float* grad_confidence,
                                                      double* grad_denominator, int64_t begin, int64_t end) {
  AffinityRowsBackwardLoop(g, grad_confidence, grad_denominator, begin, end);
}

// ---- Vector loop.

// Rows [begin, end) of the flattened B x H rows, kAffinityChunk pixels of a row at a time: AffinityAt's
// arithmetic in the same order, laid out neighbour-major so that the positions, the tanh, the
// normalisation and the planar stores vectorise over the pixels; only the confidence's taps stay scalar.
// Per pixel with 8-lane vectors over the neighbours it took ~15 ms at 384 x 512.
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
          py[k][l] = static_cast<float>(y + kNlspnDy[k]) + g[l * 24 + 2 * k];
          px[k][l] = static_cast<float>(x0 + l + kNlspnDx[k]) + g[l * 24 + 2 * k + 1];
          u[k][l] = math::Tanh(g[l * 24 + 16 + k]) * pr.inv_norm;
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

// The backward: per pixel, its loops over the neighbours compiled per CPU target.
RAYFUSION_CPU_CLONES void AffinityRowsBackward(const AffinityGradProblem& g, float* grad_confidence,
                                               double* grad_denominator, int64_t begin, int64_t end) {
  AffinityRowsBackwardLoop(g, grad_confidence, grad_denominator, begin, end);
}

// ---- Forward.

void CheckGuidance(const char* what, const torch::Tensor& guidance, const torch::Tensor& confidence) {
  RAYFUSION_CHECK(guidance.device().is_cpu() && guidance.dim() == 4 && guidance.size(1) == 24,
                  what, ": guidance must be a CPU B x 24 x H x W map, got ", guidance.sizes());
  RAYFUSION_CHECK(confidence.device().is_cpu() && confidence.dim() == 4 && confidence.size(1) == 1 &&
                      confidence.size(0) == guidance.size(0) && confidence.size(2) == guidance.size(2) &&
                      confidence.size(3) == guidance.size(3),
                  what, ": confidence must be a CPU B x 1 x H x W map matching ", guidance.sizes(), ", got ",
                  confidence.sizes());
}

// As the torch ops: gamma * 8 + 1e-8 in float, then divided by.
float AffinityDenominator(double gamma) { return static_cast<float>(gamma) * 8.0f + 1e-8f; }

NlspnAffinityMaps NLSPNAffinitiesCpu(const torch::Tensor& guidance_in, const torch::Tensor& confidence_in, double gamma,
                                     KernelPath path) {
  CheckGuidance("NLSPN affinity kernel", guidance_in, confidence_in);
  RAYFUSION_RECORD_KERNEL("rayfusion::nlspn_affinities", guidance_in);
  const torch::Tensor guidance = ChannelsLastFloat(guidance_in), confidence = ContiguousFloat(confidence_in);
  const int64_t B = guidance.size(0), H = guidance.size(2), W = guidance.size(3);
  const auto options = guidance.options().memory_format(at::MemoryFormat::Contiguous);
  NlspnAffinityMaps out{torch::empty({B, 9, H, W}, options), torch::empty({B, 8, H, W}, options),
                        torch::empty({B, 8, H, W}, options), torch::Tensor()};
  const AffinityProblem problem{guidance.data_ptr<float>(), confidence.data_ptr<float>(), out.weights.data_ptr<float>(),
                                out.pos_x.data_ptr<float>(), out.pos_y.data_ptr<float>(), H, W,
                                1.0f / AffinityDenominator(gamma)};
  const auto rows = path == KernelPath::kVector ? &AffinityRows : &AffinityPixels;
  at::parallel_for(0, B * H, 4, [&](int64_t begin, int64_t end) { rows(problem, begin, end); });
  return out;
}

// ---- Backward.

// Gradients of NLSPNAffinitiesCpu's outputs for their gradients (each may be undefined = 0): of the
// guidance (channels-last), the confidence and gamma. As the torch ops' (grid_sample's zero-padding
// derivative, abs' sign(0) = 0, clamp_min's gradient at sum |a| = 1).
struct AffinityGrads {
  torch::Tensor guidance, confidence;
  double gamma = 0.0;
};
AffinityGrads NLSPNAffinitiesBackwardCpu(const torch::Tensor& guidance_in, const torch::Tensor& confidence_in,
                                         double gamma, const torch::Tensor& grad_weights_in,
                                         const torch::Tensor& grad_pos_x_in, const torch::Tensor& grad_pos_y_in,
                                         KernelPath path) {
  CheckGuidance("NLSPN affinity backward kernel", guidance_in, confidence_in);
  RAYFUSION_RECORD_KERNEL("rayfusion::nlspn_affinities_backward", guidance_in);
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
  AffinityGrads grads;
  grads.guidance = torch::empty_like(guidance);  // channels-last, as guidance
  const int threads = std::max(1, at::get_num_threads());
  torch::Tensor conf_grads = torch::zeros({threads, N}, confidence.options());
  std::vector<double> denominator_grads(static_cast<size_t>(threads), 0.0);
  const AffinityGradProblem problem{
      {guidance.data_ptr<float>(), confidence.data_ptr<float>(), nullptr, nullptr, nullptr, H, W,
       1.0f / AffinityDenominator(gamma)},
      DataOrNull<float>(grad_weights), DataOrNull<float>(grad_pos_x), DataOrNull<float>(grad_pos_y),
      grads.guidance.data_ptr<float>()};
  float* cg = conf_grads.data_ptr<float>();
  const auto rows = path == KernelPath::kVector ? &AffinityRowsBackward : &AffinityRowsBackwardScalar;
  at::parallel_for(0, B * H, 4, [&](int64_t begin, int64_t end) {
    const int tid = at::get_thread_num();
    RAYFUSION_CHECK(tid >= 0 && tid < threads, "NLSPN affinity backward kernel: thread ", tid, " of ", threads);
    rows(problem, cg + tid * N, &denominator_grads[static_cast<size_t>(tid)], begin, end);
  });
  grads.confidence = conf_grads.sum(0).view({B, 1, H, W});
  double denominator = 0.0;
  for (double d : denominator_grads) denominator += d;
  grads.gamma = 8.0 * denominator;  // d(8 gamma + 1e-8) / d gamma
  return grads;
}

using torch::autograd::AutogradContext;
using torch::autograd::tensor_list;

class NLSPNAffinityFunction : public torch::autograd::Function<NLSPNAffinityFunction> {
 public:
  static tensor_list forward(AutogradContext* ctx, const torch::Tensor& guidance, const torch::Tensor& confidence,
                             const torch::Tensor& gamma, int64_t path) {
    NlspnAffinityMaps a = NLSPNAffinitiesCpu(guidance, confidence, gamma.item<double>(), static_cast<KernelPath>(path));
    // The inputs only (24 + 1 maps): the backward recomputes each pixel's taps and tanh.
    ctx->save_for_backward({guidance, confidence, gamma});
    ctx->saved_data["path"] = path;
    return {a.weights, a.pos_x, a.pos_y};
  }

  static tensor_list backward(AutogradContext* ctx, tensor_list grad_outputs) {
    const auto saved = ctx->get_saved_variables();
    const AffinityGrads g =
        NLSPNAffinitiesBackwardCpu(saved[0], saved[1], saved[2].item<double>(), grad_outputs[0], grad_outputs[1],
                                   grad_outputs[2], static_cast<KernelPath>(ctx->saved_data["path"].toInt()));
    return {g.guidance, g.confidence, torch::full_like(saved[2], g.gamma), torch::Tensor()};
  }
};

// ---- Torch-op reference.

// The neighbours' positions at their offsets and TGASS; outside the image the confidence is 0 (such a
// neighbour gets no weight).
NlspnAffinityMaps NlspnAffinitiesTorchOps(const torch::Tensor& out, const torch::Tensor& confidence,
                                          const torch::Tensor& gamma) {
  const int64_t B = out.size(0), H = out.size(2), W = out.size(3);
  const auto opts = out.options();
  const torch::Tensor guidance = out.contiguous();  // NCHW: read per channel
  const torch::Tensor offsets = guidance.index({Slice(), Slice(0, 16)}).view({B, 8, 2, H, W});  // (dy, dx)
  const torch::Tensor raw_affinity = guidance.index({Slice(), Slice(16, 24)});
  const torch::Tensor base_y = torch::tensor(std::vector<float>(kNlspnDy, kNlspnDy + 8), opts).view({1, 8, 1, 1});
  const torch::Tensor base_x = torch::tensor(std::vector<float>(kNlspnDx, kNlspnDx + 8), opts).view({1, 8, 1, 1});
  const torch::Tensor ys = torch::arange(H, opts).view({1, 1, H, 1});
  const torch::Tensor xs = torch::arange(W, opts).view({1, 1, 1, W});
  NlspnAffinityMaps maps;
  maps.pos_y = ys + base_y + offsets.select(2, 0);  // B x 8 x H x W
  maps.pos_x = xs + base_x + offsets.select(2, 1);
  maps.grid = NlspnNeighbourGrid(maps.pos_x, maps.pos_y);
  const auto zeros_outside =
      F::GridSampleFuncOptions().mode(torch::kBilinear).padding_mode(torch::kZeros).align_corners(true);
  torch::Tensor affinity = torch::tanh(raw_affinity) / (gamma * 8.0 + 1e-8);
  affinity = affinity * F::grid_sample(confidence, maps.grid, zeros_outside).view({B, 8, H, W});
  const torch::Tensor abs_sum = affinity.abs().sum(1, true).clamp_min(1.0);
  affinity = affinity / abs_sum;
  maps.weights = torch::cat({affinity, 1.0 - affinity.sum(1, true)}, 1);
  return maps;
}

// ---- Support bounds: problem, loops (scalar and vector), forward, torch-op reference.

struct SupportProblem {
  const float* coarse;  // B x 1 x H x W
  const float* sparse;
  float* lower;
  float* upper;
  int64_t H, W, r;  // r: the window's radius
};

// Output rows [begin, end) of the flattened B x H rows. hi / lo: a row buffer with r cells of padding on
// each side, which the column pass fills with the window column's max / min (+-inf past the border, as
// the pooling's padding).
inline __attribute__((always_inline)) void SupportBoundRowsLoop(const SupportProblem& pr, int64_t begin, int64_t end) {
  const int64_t H = pr.H, W = pr.W, r = pr.r;
  const float inf = std::numeric_limits<float>::infinity();
  std::vector<float> hi_row(static_cast<size_t>(W + 2 * r)), lo_row(static_cast<size_t>(W + 2 * r));
  float* __restrict__ hi = hi_row.data();
  float* __restrict__ lo = lo_row.data();
  for (int64_t row = begin; row < end; ++row) {
    const int64_t b = row / H, y = row % H;
    std::fill(hi, hi + W + 2 * r, -inf);
    std::fill(lo, lo + W + 2 * r, inf);
    for (int64_t yy = std::max<int64_t>(0, y - r); yy <= std::min<int64_t>(H - 1, y + r); ++yy) {
      const float* __restrict__ c = pr.coarse + (b * H + yy) * W;
      const float* __restrict__ s = pr.sparse + (b * H + yy) * W;
      float* __restrict__ h = hi + r;
      float* __restrict__ l = lo + r;
      for (int64_t x = 0; x < W; ++x) {
        const bool valid = s[x] > 0.0f;
        h[x] = MaxOrNan(h[x], valid ? MaxOrNan(c[x], s[x]) : c[x]);
        l[x] = MinOrNan(l[x], valid ? MinOrNan(c[x], s[x]) : c[x]);
      }
    }
    float* __restrict__ up = pr.upper + row * W;
    float* __restrict__ down = pr.lower + row * W;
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
RAYFUSION_SCALAR_LOOP void SupportBoundRowsScalar(const SupportProblem& pr, int64_t begin, int64_t end) {
  SupportBoundRowsLoop(pr, begin, end);
}
RAYFUSION_CPU_CLONES void SupportBoundRows(const SupportProblem& pr, int64_t begin, int64_t end) {
  SupportBoundRowsLoop(pr, begin, end);
}

void CheckDepthMap(const char* name, const torch::Tensor& t, const torch::Tensor& like) {
  RAYFUSION_CHECK(t.device().is_cpu() && t.dim() == 4 && t.size(1) == 1 && t.size(0) == like.size(0) &&
                      t.size(2) == like.size(2) && t.size(3) == like.size(3),
                  "support bounds kernel: ", name, " must be a CPU B x 1 x H x W map matching ", like.sizes(), ", got ",
                  t.sizes());
}

SupportBounds LocalSupportBoundsCpu(const torch::Tensor& coarse_m, const torch::Tensor& sparse_depth_m,
                                    int64_t window_px, KernelPath path) {
  CheckDepthMap("coarse depth", coarse_m, coarse_m);
  CheckDepthMap("sparse depth", sparse_depth_m, coarse_m);
  RAYFUSION_RECORD_KERNEL("rayfusion::local_support_bounds", coarse_m);
  const torch::Tensor coarse = ContiguousFloat(coarse_m), sparse = ContiguousFloat(sparse_depth_m);
  const int64_t B = coarse.size(0), H = coarse.size(2), W = coarse.size(3);
  SupportBounds bounds{torch::empty_like(coarse), torch::empty_like(coarse)};
  const SupportProblem problem{coarse.data_ptr<float>(),         sparse.data_ptr<float>(),
                               bounds.lower_m.data_ptr<float>(), bounds.upper_m.data_ptr<float>(),
                               H, W, window_px / 2};
  const auto rows = path == KernelPath::kVector ? &SupportBoundRows : &SupportBoundRowsScalar;
  at::parallel_for(0, B * H, 8, [&](int64_t begin, int64_t end) { rows(problem, begin, end); });
  return bounds;
}

// The four window maxima (of D_t, the samples, and of their negatives for the minima) as the channels of
// one pooling, separably: a window x 1 then a 1 x window pass (max is exact either way).
SupportBounds LocalSupportBoundsTorchOps(const torch::Tensor& coarse, const torch::Tensor& sparse_depth_m,
                                         int64_t window_px) {
  const torch::Tensor valid = sparse_depth_m > 0;
  const double inf = std::numeric_limits<double>::infinity();
  const torch::Tensor maps = torch::cat({coarse, torch::where(valid, sparse_depth_m, -inf), -coarse,
                                         torch::where(valid, -sparse_depth_m, -inf)}, 1);
  const int64_t r = window_px / 2;
  const torch::Tensor maxima =
      F::max_pool2d(F::max_pool2d(maps, F::MaxPool2dFuncOptions({window_px, 1}).stride(1).padding({r, 0})),
                    F::MaxPool2dFuncOptions({1, window_px}).stride(1).padding({0, r}));
  return {-torch::maximum(maxima.narrow(1, 2, 1), maxima.narrow(1, 3, 1)),
          torch::maximum(maxima.narrow(1, 0, 1), maxima.narrow(1, 1, 1))};
}

}  // namespace

torch::Tensor NlspnNeighbourGrid(const torch::Tensor& pos_x, const torch::Tensor& pos_y) {
  const int64_t B = pos_x.size(0), H = pos_x.size(2), W = pos_x.size(3);
  const double sx = 2.0 / static_cast<double>(std::max<int64_t>(W - 1, 1));
  const double sy = 2.0 / static_cast<double>(std::max<int64_t>(H - 1, 1));
  return torch::stack({pos_x * sx - 1.0, pos_y * sy - 1.0}, -1).view({B, 8 * H, W, 2});
}

// ---- The ops.

NlspnAffinityMaps NlspnAffinities(const torch::Tensor& guidance, const torch::Tensor& confidence,
                                  const torch::Tensor& gamma) {
  const KernelPath path = PathWhere(KernelFits(guidance));
  if (path == KernelPath::kTorchOps) return NlspnAffinitiesTorchOps(guidance, confidence, gamma);
  if (!torch::GradMode::is_enabled()) return NLSPNAffinitiesCpu(guidance, confidence, gamma.item<double>(), path);
  const tensor_list out = NLSPNAffinityFunction::apply(guidance, confidence, gamma, static_cast<int64_t>(path));
  return {out[0], out[1], out[2], torch::Tensor()};
}

SupportBounds LocalSupportBounds(const torch::Tensor& coarse_m, const torch::Tensor& sparse_depth_m, int64_t window_px) {
  RAYFUSION_CHECK(window_px > 0 && window_px % 2 == 1, "support window of ", window_px, " px: must be odd and > 0");
  const KernelPath path = PathWhere(KernelFits(coarse_m) && sparse_depth_m.device().is_cpu());
  torch::NoGradGuard no_grad;  // bounds only: they carry no gradient
  if (path == KernelPath::kTorchOps) return LocalSupportBoundsTorchOps(coarse_m.detach(), sparse_depth_m, window_px);
  return LocalSupportBoundsCpu(coarse_m.detach(), sparse_depth_m, window_px, path);
}

}  // namespace kernels
}  // namespace rayfusion
