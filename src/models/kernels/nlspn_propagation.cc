// NLSPN's propagation (nlspn.h NlspnPropagate): the steps on the CPU, one pass over the image per step,
// sampling the depth in place.
#include <ATen/Parallel.h>

#include <algorithm>
#include <cstring>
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

// ---- Problem.

struct PropagationProblem {
  const float* affinity;  // B x 8 x H x W
  const float* centre;    // B x 1 x H x W
  const float* pos_x;     // B x 8 x H x W, column of each neighbour, pixels
  const float* pos_y;     // B x 8 x H x W, row
  const float* sparse;    // B x 1 x H x W, or null (no reset)
  int64_t H, W;
};

// The backward of one step for rows [begin, end): with g_u = the gradient of the step's output before the
// sparse reset (0 at reset pixels), accumulates the gradients of centre, affinity and the neighbour
// positions, writes centre * g_u (the own-pixel part of the input's gradient) and adds the bilinear taps'
// parts, which land on arbitrary pixels, to a scatter buffer (one per thread, summed afterwards). Border
// padding: a clamped coordinate passes no gradient (as grid_sample's), and at the last row / column the
// missing tap gives a one-sided 0 slope.
struct PropagationGradProblem {
  PropagationProblem fwd;
  const float* grad_out;  // gradient of the step's output (after the reset)
  float* grad_affinity;   // B x 8 x H x W, accumulated
  float* grad_centre;     // B x 1 x H x W, accumulated
  float* grad_pos_x;      // B x 8 x H x W, accumulated
  float* grad_pos_y;
};

// One neighbour of one row of the backward, pixels [begin, W).
struct NeighbourGradRow {
  const float* pos_x;
  const float* pos_y;
  const float* affinity;
  const float* gu;     // the row's step-output gradient (0 at reset pixels: skipped)
  const float* image;  // the step's input, H x W
  float* ga_out;       // accumulated gradients of the affinity and the position
  float* gpx;
  float* gpy;
  float* image_grad;  // H x W, this thread's scatter buffer
};

// ---- Scalar loop.

// A bilinear tap of an H x W image with border padding: the coordinate (sx, sy) clamped into the image, then
// its corners' offsets and fractions. A NaN coordinate lands on pixel 0 (max(NaN, 0) = 0 here, as MAXPS
// gives its second operand), never outside.
struct BorderTap {
  int64_t i00, i01, i10, i11;
  float tx, ty;
};
inline __attribute__((always_inline)) BorderTap LocateBorderTap(float sx, float sy, int64_t H, int64_t W) {
  const float x_max = static_cast<float>(W - 1), y_max = static_cast<float>(H - 1);
  const float px_low = sx > 0.0f ? sx : 0.0f, py_low = sy > 0.0f ? sy : 0.0f;
  const float px = px_low < x_max ? px_low : x_max, py = py_low < y_max ? py_low : y_max;
  const int64_t x0 = static_cast<int64_t>(px), y0 = static_cast<int64_t>(py);
  const int64_t x1 = std::min<int64_t>(x0 + 1, W - 1), y1 = std::min<int64_t>(y0 + 1, H - 1);
  return {y0 * W + x0, y0 * W + x1, y1 * W + x0, y1 * W + x1, px - static_cast<float>(x0), py - static_cast<float>(y0)};
}

// acc[x] += affinity[x] * bilinear(image at (pos_x[x], pos_y[x]), border padding) for x in [begin, W): one
// neighbour of one row of PropagateRows.
inline __attribute__((always_inline)) void PropagateNeighbourScalar(const float* pos_x, const float* pos_y,
                                                                    const float* affinity, const float* image,
                                                                    float* acc, int64_t begin, int64_t H, int64_t W) {
  for (int64_t x = begin; x < W; ++x) {
    const BorderTap t = LocateBorderTap(pos_x[x], pos_y[x], H, W);
    const float top = (1.0f - t.tx) * image[t.i00] + t.tx * image[t.i01];
    const float bottom = (1.0f - t.tx) * image[t.i10] + t.tx * image[t.i11];
    acc[x] += affinity[x] * ((1.0f - t.ty) * top + t.ty * bottom);
  }
}

// The backward of PropagateNeighbourScalar, clamped as the forward; a clamped coordinate passes no position
// gradient.
inline __attribute__((always_inline)) void PropagateNeighbourBackwardScalar(const NeighbourGradRow& r, int64_t begin,
                                                                            int64_t H, int64_t W) {
  const float x_max = static_cast<float>(W - 1), y_max = static_cast<float>(H - 1);
  for (int64_t x = begin; x < W; ++x) {
    const float gu = r.gu[x];
    if (gu == 0.0f) continue;
    const float sx = r.pos_x[x], sy = r.pos_y[x];
    const bool inside_x = sx >= 0.0f && sx <= x_max, inside_y = sy >= 0.0f && sy <= y_max;
    const BorderTap t = LocateBorderTap(sx, sy, H, W);
    const float tx = t.tx, ty = t.ty;
    const float i00 = r.image[t.i00], i01 = r.image[t.i01], i10 = r.image[t.i10], i11 = r.image[t.i11];
    const float top = (1.0f - tx) * i00 + tx * i01, bottom = (1.0f - tx) * i10 + tx * i11;
    const float ga = gu * r.affinity[x];
    r.ga_out[x] += gu * ((1.0f - ty) * top + ty * bottom);
    if (inside_x) r.gpx[x] += ga * ((1.0f - ty) * (i01 - i00) + ty * (i11 - i10));
    if (inside_y) r.gpy[x] += ga * (bottom - top);
    r.image_grad[t.i00] += ga * (1.0f - tx) * (1.0f - ty);
    r.image_grad[t.i01] += ga * tx * (1.0f - ty);
    r.image_grad[t.i10] += ga * (1.0f - tx) * ty;
    r.image_grad[t.i11] += ga * tx * ty;
  }
}

// ---- Vector loop: 16 pixels at a time with AVX-512 gathers (GCC does not vectorise the gathers by itself:
// the 18 steps at 384 x 512 took ~100 ms as the scalar loop). The rest of the row (W mod 16) runs the
// scalar loop, compiled for AVX-512 with it.

#if RAYFUSION_HAVE_AVX512
using vec::LoadVec;
using vec::StoreVec;
using vec::VecF;
using vec::VecI;

// LocateBorderTap for 16 coordinates (32-bit offsets).
struct Taps16 {
  VecI i00, i01, i10, i11;
  VecF tx, ty;
};
RAYFUSION_AVX512 inline __attribute__((always_inline)) Taps16 LocateTaps16(VecF sx, VecF sy, int64_t H, int64_t W) {
  const VecF zero{};
  const VecF px = vec::Min(vec::Max(sx, zero), VecF{} + static_cast<float>(W - 1));
  const VecF py = vec::Min(vec::Max(sy, zero), VecF{} + static_cast<float>(H - 1));
  const VecI x0 = vec::TruncToInt(px), y0 = vec::TruncToInt(py);
  const VecI x1 = vec::Min(x0 + 1, VecI{} + static_cast<int32_t>(W - 1));
  const VecI r0 = y0 * static_cast<int32_t>(W);
  const VecI r1 = vec::Min(y0 + 1, VecI{} + static_cast<int32_t>(H - 1)) * static_cast<int32_t>(W);
  return {r0 + x0, r0 + x1, r1 + x0, r1 + x1, px - vec::ToFloat(x0), py - vec::ToFloat(y0)};
}

RAYFUSION_AVX512 void PropagateNeighbourVector(const float* pos_x, const float* pos_y, const float* affinity,
                                               const float* image, float* acc, int64_t H, int64_t W) {
  const VecF one = VecF{} + 1.0f;
  int64_t x = 0;
  for (; x + vec::kLanes <= W; x += vec::kLanes) {
    const Taps16 t = LocateTaps16(LoadVec(pos_x + x), LoadVec(pos_y + x), H, W);
    const VecF v00 = vec::Gather(image, t.i00), v01 = vec::Gather(image, t.i01);
    const VecF v10 = vec::Gather(image, t.i10), v11 = vec::Gather(image, t.i11);
    const VecF ux = one - t.tx;
    const VecF top = vec::Fmadd(t.tx, v01, ux * v00);
    const VecF bottom = vec::Fmadd(t.tx, v11, ux * v10);
    const VecF v = vec::Fmadd(t.ty, bottom, (one - t.ty) * top);
    StoreVec(vec::Fmadd(LoadVec(affinity + x), v, LoadVec(acc + x)), acc + x);
  }
  PropagateNeighbourScalar(pos_x, pos_y, affinity, image, acc, x, H, W);
}

// The backward's vector loop; only the scatter into image_grad (whose taps of neighbouring pixels collide)
// stays scalar, lane by lane in the scalar loop's order.
RAYFUSION_AVX512 void PropagateNeighbourBackwardVector(const NeighbourGradRow& r, int64_t H, int64_t W) {
  const VecF zero{}, one = VecF{} + 1.0f;
  const VecF x_max = VecF{} + static_cast<float>(W - 1), y_max = VecF{} + static_cast<float>(H - 1);
  alignas(64) int32_t index[4][vec::kLanes];
  alignas(64) float value[4][vec::kLanes];
  int64_t x = 0;
  for (; x + vec::kLanes <= W; x += vec::kLanes) {
    const VecF gu = LoadVec(r.gu + x);
    const vec::Mask live = vec::NotEqual(gu, zero);
    if (live == 0) continue;
    const VecF sx = LoadVec(r.pos_x + x), sy = LoadVec(r.pos_y + x);
    const vec::Mask inside_x = vec::Within(sx, zero, x_max), inside_y = vec::Within(sy, zero, y_max);
    const Taps16 t = LocateTaps16(sx, sy, H, W);
    const VecF tx = t.tx, ty = t.ty;
    const VecF ux = one - tx, uy = one - ty;
    const VecF v00 = vec::Gather(r.image, t.i00), v01 = vec::Gather(r.image, t.i01);
    const VecF v10 = vec::Gather(r.image, t.i10), v11 = vec::Gather(r.image, t.i11);
    // The sums of two products as explicit FMAs, the second product fused (the roundings GCC gave the
    // intrinsics' a * b + c * d, which it evaluated right to left).
    const VecF top = vec::Fmadd(tx, v01, ux * v00);
    const VecF bottom = vec::Fmadd(tx, v11, ux * v10);
    const VecF ga = gu * LoadVec(r.affinity + x);
    const VecF sample = vec::Fmadd(ty, bottom, uy * top);
    StoreVec(vec::MaskAdd(LoadVec(r.ga_out + x), live, gu * sample), r.ga_out + x);
    const VecF slope_x = vec::Fmadd(ty, v11 - v10, uy * (v01 - v00));
    StoreVec(vec::MaskAdd(LoadVec(r.gpx + x), live & inside_x, ga * slope_x), r.gpx + x);
    StoreVec(vec::MaskAdd(LoadVec(r.gpy + x), live & inside_y, ga * (bottom - top)), r.gpy + x);
    std::memcpy(index[0], &t.i00, sizeof(t.i00));
    std::memcpy(index[1], &t.i01, sizeof(t.i01));
    std::memcpy(index[2], &t.i10, sizeof(t.i10));
    std::memcpy(index[3], &t.i11, sizeof(t.i11));
    StoreVec(ga * ux * uy, value[0]);
    StoreVec(ga * tx * uy, value[1]);
    StoreVec(ga * ux * ty, value[2]);
    StoreVec(ga * tx * ty, value[3]);
    for (int lane = 0; lane < vec::kLanes; ++lane) {
      if (!((live >> lane) & 1)) continue;
      for (int c = 0; c < 4; ++c) r.image_grad[index[c][lane]] += value[c][lane];
    }
  }
  PropagateNeighbourBackwardScalar(r, x, H, W);
}
#endif

// Whether the vector loops may run: asked for, on a CPU with AVX-512, and offsets within 32 bits.
bool UseVectorLoop(KernelPath path, int64_t H, int64_t W) {
  return path == KernelPath::kVector && vec::CpuHasAvx512() && H * W < (int64_t{1} << 31);
}

// One propagation step for the image rows [begin, end) of the flattened B x H rows: dst from src, one
// neighbour at a time along the row.
void PropagateRows(const PropagationProblem& pr, const float* src, float* dst, int64_t begin, int64_t end,
                   bool vector) {
  const int64_t H = pr.H, W = pr.W;
  std::vector<float> acc_row(static_cast<size_t>(W));
  float* __restrict__ acc = acc_row.data();
  for (int64_t row = begin; row < end; ++row) {
    const int64_t b = row / H, y = row % H;
    const float* __restrict__ image = src + b * H * W;
    const float* __restrict__ own = src + row * W;
    const float* __restrict__ centre = pr.centre + row * W;
    for (int64_t x = 0; x < W; ++x) acc[x] = centre[x] * own[x];
    for (int64_t k = 0; k < 8; ++k) {
      const int64_t off = ((b * 8 + k) * H + y) * W;
#if RAYFUSION_HAVE_AVX512
      if (vector) {
        PropagateNeighbourVector(pr.pos_x + off, pr.pos_y + off, pr.affinity + off, image, acc, H, W);
        continue;
      }
#endif
      PropagateNeighbourScalar(pr.pos_x + off, pr.pos_y + off, pr.affinity + off, image, acc, 0, H, W);
    }
    float* __restrict__ out = dst + row * W;
    const float* __restrict__ sparse = pr.sparse ? pr.sparse + row * W : nullptr;
    for (int64_t x = 0; x < W; ++x) out[x] = (sparse && sparse[x] > 0.0f) ? sparse[x] : acc[x];
  }
}

RAYFUSION_CPU_CLONES void PropagateRowsBackward(const PropagationGradProblem& g, const float* src, float* grad_src,
                                                float* scatter, int64_t begin, int64_t end, bool vector) {
  const PropagationProblem& pr = g.fwd;
  const int64_t H = pr.H, W = pr.W;
  std::vector<float> gu_row(static_cast<size_t>(W));
  float* __restrict__ gu = gu_row.data();
  for (int64_t row = begin; row < end; ++row) {
    const int64_t b = row / H, y = row % H;
    const float* __restrict__ go = g.grad_out + row * W;
    const float* __restrict__ own = src + row * W;
    const float* __restrict__ centre = pr.centre + row * W;
    const float* __restrict__ sparse = pr.sparse ? pr.sparse + row * W : nullptr;
    float* __restrict__ gc = g.grad_centre + row * W;
    float* __restrict__ gs = grad_src + row * W;
    for (int64_t x = 0; x < W; ++x) {
      gu[x] = (sparse && sparse[x] > 0.0f) ? 0.0f : go[x];
      gc[x] += gu[x] * own[x];
      gs[x] = centre[x] * gu[x];
    }
    // One neighbour at a time along the row: six contiguous streams per loop instead of 40 per pixel.
    for (int64_t k = 0; k < 8; ++k) {
      const int64_t off = ((b * 8 + k) * H + y) * W;
      const NeighbourGradRow r{pr.pos_x + off,     pr.pos_y + off,       pr.affinity + off,
                               gu,                 src + b * H * W,      g.grad_affinity + off,
                               g.grad_pos_x + off, g.grad_pos_y + off,   scatter + b * H * W};
#if RAYFUSION_HAVE_AVX512
      if (vector) {
        PropagateNeighbourBackwardVector(r, H, W);
        continue;
      }
#endif
      PropagateNeighbourBackwardScalar(r, 0, H, W);
    }
  }
}

// ---- Forward.

void CheckPropagationShapes(const char* what, const torch::Tensor& depth_m, const torch::Tensor& affinity,
                            const torch::Tensor& centre, const torch::Tensor& pos_x, const torch::Tensor& pos_y,
                            const torch::Tensor& sparse_depth_m) {
  RAYFUSION_CHECK(depth_m.dim() == 4 && depth_m.size(1) == 1 && affinity.dim() == 4 && affinity.size(1) == 8 &&
                      centre.sizes() == depth_m.sizes() && pos_x.sizes() == affinity.sizes() &&
                      pos_y.sizes() == affinity.sizes() && affinity.size(0) == depth_m.size(0) &&
                      affinity.size(2) == depth_m.size(2) && affinity.size(3) == depth_m.size(3) &&
                      (!sparse_depth_m.defined() || sparse_depth_m.sizes() == depth_m.sizes()),
                  what, ": expected depth, centre (and sparse) B x 1 x H x W and affinity, positions B x 8 x H x W, "
                  "got ", depth_m.sizes(), ", ", affinity.sizes(), ", ", centre.sizes(), ", ", pos_x.sizes());
}

// The steps on float32 CPU maps; with `iterates`, also returns every step's input depth (iterations x B x 1
// x H x W) for the backward.
torch::Tensor NLSPNPropagateCpu(const torch::Tensor& depth_m, const torch::Tensor& affinity, const torch::Tensor& centre,
                                const torch::Tensor& pos_x, const torch::Tensor& pos_y, const torch::Tensor& sparse_depth_m,
                                int64_t iterations, KernelPath path, torch::Tensor* iterates = nullptr) {
  CheckPropagationShapes("NLSPN kernel", depth_m, affinity, centre, pos_x, pos_y, sparse_depth_m);
  RAYFUSION_RECORD_KERNEL("rayfusion::nlspn_propagate", affinity);
  const int64_t B = depth_m.size(0), H = depth_m.size(2), W = depth_m.size(3);
  const torch::Tensor a = affinity.contiguous(), c = centre.contiguous(), px = pos_x.contiguous(), py = pos_y.contiguous();
  const torch::Tensor sparse = sparse_depth_m.defined() ? sparse_depth_m.contiguous() : torch::Tensor();
  const PropagationProblem problem{a.data_ptr<float>(),  c.data_ptr<float>(),       px.data_ptr<float>(),
                                   py.data_ptr<float>(), DataOrNull<float>(sparse), H, W};
  const bool vector = UseVectorLoop(path, H, W);
  torch::Tensor current = depth_m.contiguous().clone(), next = torch::empty_like(current);
  if (iterates) *iterates = torch::empty({iterations, B, 1, H, W}, current.options());
  for (int64_t it = 0; it < iterations; ++it) {
    if (iterates) iterates->select(0, it).copy_(current);
    const float* src = current.data_ptr<float>();
    float* dst = next.data_ptr<float>();
    at::parallel_for(0, B * H, 8, [&](int64_t begin, int64_t end) { PropagateRows(problem, src, dst, begin, end, vector); });
    std::swap(current, next);
  }
  return current;
}

// ---- Backward.

// Gradients of NLSPNPropagateCpu's result for its gradient grad_out (B x 1 x H x W), from the iterates it
// returned: of the initial depth, affinity, centre and the neighbour positions (none for the sparse depth,
// an input).
struct PropagationGrads {
  torch::Tensor depth, affinity, centre, pos_x, pos_y;
};
PropagationGrads NLSPNPropagateBackwardCpu(const torch::Tensor& iterates, const torch::Tensor& affinity,
                                           const torch::Tensor& centre, const torch::Tensor& pos_x,
                                           const torch::Tensor& pos_y, const torch::Tensor& sparse_depth_m,
                                           const torch::Tensor& grad_out, KernelPath path) {
  RAYFUSION_CHECK(iterates.dim() == 5 && iterates.size(0) >= 1, "NLSPN backward kernel: expected the iterations x B x "
                  "1 x H x W steps' inputs, got ", iterates.sizes());
  CheckPropagationShapes("NLSPN backward kernel", iterates.select(0, 0), affinity, centre, pos_x, pos_y,
                         sparse_depth_m);
  RAYFUSION_CHECK(grad_out.sizes() == centre.sizes(), "NLSPN backward kernel: output gradient must be ",
                  centre.sizes(), ", got ", grad_out.sizes());
  RAYFUSION_RECORD_KERNEL("rayfusion::nlspn_propagate_backward", affinity);
  const int64_t T = iterates.size(0), B = centre.size(0), H = centre.size(2), W = centre.size(3), N = B * H * W;
  const torch::Tensor steps = iterates.contiguous();
  const torch::Tensor a = affinity.contiguous(), c = centre.contiguous(), px = pos_x.contiguous(), py = pos_y.contiguous();
  const torch::Tensor sparse = sparse_depth_m.defined() ? sparse_depth_m.contiguous() : torch::Tensor();
  PropagationGrads grads{torch::Tensor(), torch::zeros_like(a), torch::zeros_like(c), torch::zeros_like(px),
                         torch::zeros_like(py)};
  torch::Tensor grad = grad_out.to(torch::kFloat32).contiguous().clone(), grad_src = torch::empty_like(grad);
  // One scatter buffer per thread: a tap's gradient lands on whichever pixel the offset points at.
  const int threads = std::max(1, at::get_num_threads());
  torch::Tensor scatter = torch::empty({threads, N}, grad.options());
  const PropagationGradProblem problem{
      {a.data_ptr<float>(), c.data_ptr<float>(), px.data_ptr<float>(), py.data_ptr<float>(), DataOrNull<float>(sparse),
       H, W},
      grad.data_ptr<float>(), grads.affinity.data_ptr<float>(), grads.centre.data_ptr<float>(),
      grads.pos_x.data_ptr<float>(), grads.pos_y.data_ptr<float>()};
  const bool vector = UseVectorLoop(path, H, W);
  for (int64_t it = T - 1; it >= 0; --it) {
    scatter.zero_();
    const float* src = steps.data_ptr<float>() + it * N;
    float* gs = grad_src.data_ptr<float>();
    float* sc = scatter.data_ptr<float>();
    at::parallel_for(0, B * H, 8, [&](int64_t begin, int64_t end) {
      const int tid = at::get_thread_num();
      RAYFUSION_CHECK(tid >= 0 && tid < threads, "NLSPN backward kernel: thread ", tid, " of ", threads);
      PropagateRowsBackward(problem, src, gs, sc + tid * N, begin, end, vector);
    });
    torch::add_out(grad, grad_src, scatter.sum(0).view_as(grad));  // grad aliases problem.grad_out
  }
  grads.depth = grad;
  return grads;
}

using torch::autograd::AutogradContext;
using torch::autograd::tensor_list;

class NLSPNPropagateFunction : public torch::autograd::Function<NLSPNPropagateFunction> {
 public:
  static torch::Tensor forward(AutogradContext* ctx, const torch::Tensor& depth_m, const torch::Tensor& affinity,
                               const torch::Tensor& centre, const torch::Tensor& pos_x, const torch::Tensor& pos_y,
                               const torch::Tensor& sparse_depth_m, int64_t iterations, int64_t path) {
    const torch::Tensor sparse = sparse_depth_m.numel() ? sparse_depth_m : torch::Tensor();
    torch::Tensor iterates;
    torch::Tensor out = NLSPNPropagateCpu(depth_m, affinity, centre, pos_x, pos_y, sparse, iterations,
                                          static_cast<KernelPath>(path), &iterates);
    // The steps' inputs (iterations x B x H x W floats: ~3 MiB at 176 x 256) instead of autograd's
    // per-step graph of B x 8 x H x W grids, samples and products.
    ctx->saved_data["iterates"] = iterates;
    ctx->saved_data["sparse"] = sparse_depth_m;
    ctx->saved_data["path"] = path;
    ctx->save_for_backward({affinity, centre, pos_x, pos_y});
    return out;
  }

  static tensor_list backward(AutogradContext* ctx, tensor_list grad_outputs) {
    const auto saved = ctx->get_saved_variables();
    torch::Tensor sparse = ctx->saved_data["sparse"].toTensor();
    if (!sparse.numel()) sparse = torch::Tensor();
    const PropagationGrads g =
        NLSPNPropagateBackwardCpu(ctx->saved_data["iterates"].toTensor(), saved[0], saved[1], saved[2], saved[3], sparse,
                                  grad_outputs[0], static_cast<KernelPath>(ctx->saved_data["path"].toInt()));
    return {g.depth, g.affinity, g.centre, g.pos_x, g.pos_y, torch::Tensor(), torch::Tensor(), torch::Tensor()};
  }
};

// ---- Torch-op reference.

// Each step samples the depth at the 8 neighbours through one B x 8H x W x 2 grid (x, y normalised,
// align_corners). Outside the image the propagated depth is the border's: zeros there would pull every
// border pixel towards 0 m over the iterations (near-zero depths that blow up iMAE / iRMSE) whenever an
// offset reaches past the edge.
torch::Tensor NlspnPropagateTorchOps(const torch::Tensor& depth_m, const torch::Tensor& affinity,
                                     const torch::Tensor& centre, const torch::Tensor& pos_x, const torch::Tensor& pos_y,
                                     const torch::Tensor& sparse_depth_m, int64_t iterations,
                                     const torch::Tensor& affinity_grid) {
  const int64_t B = depth_m.size(0), H = depth_m.size(2), W = depth_m.size(3);
  const torch::Tensor grid = affinity_grid.defined() ? affinity_grid : NlspnNeighbourGrid(pos_x, pos_y);
  const auto border_outside =
      F::GridSampleFuncOptions().mode(torch::kBilinear).padding_mode(torch::kBorder).align_corners(true);
  torch::Tensor depth = depth_m;
  const torch::Tensor fixed = sparse_depth_m.defined() ? sparse_depth_m > 0 : torch::Tensor();
  for (int64_t k = 0; k < iterations; ++k) {
    depth = centre * depth + (affinity * F::grid_sample(depth, grid, border_outside).view({B, 8, H, W})).sum(1, true);
    if (fixed.defined()) depth = torch::where(fixed, sparse_depth_m, depth);
  }
  return depth;
}

}  // namespace

// ---- The op.

torch::Tensor NlspnPropagate(const torch::Tensor& depth_m, const torch::Tensor& affinity, const torch::Tensor& centre,
                             const torch::Tensor& pos_x, const torch::Tensor& pos_y, const torch::Tensor& sparse_depth_m,
                             int64_t iterations, const torch::Tensor& grid) {
  const bool inference = InferenceKernelFits(depth_m);
  const bool training = !inference && TrainingKernelFits(depth_m);
  const KernelPath path = PathWhere(inference || training);
  if (path == KernelPath::kTorchOps)
    return NlspnPropagateTorchOps(depth_m, affinity, centre, pos_x, pos_y, sparse_depth_m, iterations, grid);
  if (inference) return NLSPNPropagateCpu(depth_m, affinity, centre, pos_x, pos_y, sparse_depth_m, iterations, path);
  const torch::Tensor sparse = sparse_depth_m.defined() ? sparse_depth_m : torch::empty({0}, depth_m.options());
  return NLSPNPropagateFunction::apply(depth_m, affinity, centre, pos_x, pos_y, sparse, iterations,
                                       static_cast<int64_t>(path));
}

}  // namespace kernels
}  // namespace rayfusion
