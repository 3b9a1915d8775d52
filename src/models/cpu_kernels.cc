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

struct PropagationProblem {
  const float* affinity;  // B x 8 x H x W
  const float* centre;    // B x 1 x H x W
  const float* pos_x;     // B x 8 x H x W, column of each neighbour, pixels
  const float* pos_y;     // B x 8 x H x W, row
  const float* sparse;    // B x 1 x H x W, or null (no reset)
  int64_t H, W;
};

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

#if defined(__x86_64__) && defined(__GNUC__)
// LocateBorderTap for 16 coordinates (32-bit offsets).
struct Taps16 {
  __m512i i00, i01, i10, i11;
  __m512 tx, ty;
};
__attribute__((target("avx512f"), always_inline)) inline Taps16 LocateTaps16(__m512 sx, __m512 sy, int64_t H,
                                                                            int64_t W) {
  const __m512 zero = _mm512_setzero_ps();
  const __m512 px = _mm512_min_ps(_mm512_max_ps(sx, zero), _mm512_set1_ps(static_cast<float>(W - 1)));
  const __m512 py = _mm512_min_ps(_mm512_max_ps(sy, zero), _mm512_set1_ps(static_cast<float>(H - 1)));
  const __m512i one = _mm512_set1_epi32(1), width = _mm512_set1_epi32(static_cast<int32_t>(W));
  const __m512i x0 = _mm512_cvttps_epi32(px), y0 = _mm512_cvttps_epi32(py);
  const __m512i x1 = _mm512_min_epi32(_mm512_add_epi32(x0, one), _mm512_set1_epi32(static_cast<int32_t>(W - 1)));
  const __m512i r0 = _mm512_mullo_epi32(y0, width);
  const __m512i r1 = _mm512_mullo_epi32(
      _mm512_min_epi32(_mm512_add_epi32(y0, one), _mm512_set1_epi32(static_cast<int32_t>(H - 1))), width);
  return {_mm512_add_epi32(r0, x0), _mm512_add_epi32(r0, x1), _mm512_add_epi32(r1, x0), _mm512_add_epi32(r1, x1),
          _mm512_sub_ps(px, _mm512_cvtepi32_ps(x0)), _mm512_sub_ps(py, _mm512_cvtepi32_ps(y0))};
}

// PropagateNeighbourScalar 16 pixels at a time with AVX-512 gathers (GCC does not vectorise the gathers
// by itself): the 18 steps at 384 x 512 took ~100 ms as the scalar loop.
__attribute__((target("avx512f"))) void PropagateNeighbourAvx512(const float* pos_x, const float* pos_y,
                                                                 const float* affinity, const float* image, float* acc,
                                                                 int64_t H, int64_t W) {
  const __m512 one = _mm512_set1_ps(1.0f);
  int64_t x = 0;
  for (; x + 16 <= W; x += 16) {
    const Taps16 t = LocateTaps16(_mm512_loadu_ps(pos_x + x), _mm512_loadu_ps(pos_y + x), H, W);
    const __m512 v00 = _mm512_i32gather_ps(t.i00, image, 4), v01 = _mm512_i32gather_ps(t.i01, image, 4);
    const __m512 v10 = _mm512_i32gather_ps(t.i10, image, 4), v11 = _mm512_i32gather_ps(t.i11, image, 4);
    const __m512 ux = _mm512_sub_ps(one, t.tx);
    const __m512 top = _mm512_fmadd_ps(t.tx, v01, _mm512_mul_ps(ux, v00));
    const __m512 bottom = _mm512_fmadd_ps(t.tx, v11, _mm512_mul_ps(ux, v10));
    const __m512 v = _mm512_fmadd_ps(t.ty, bottom, _mm512_mul_ps(_mm512_sub_ps(one, t.ty), top));
    _mm512_storeu_ps(acc + x, _mm512_fmadd_ps(_mm512_loadu_ps(affinity + x), v, _mm512_loadu_ps(acc + x)));
  }
  PropagateNeighbourScalar(pos_x, pos_y, affinity, image, acc, x, H, W);
}
#endif

bool HasAvx512() {
#if defined(__x86_64__) && defined(__GNUC__)
  static const bool has = __builtin_cpu_supports("avx512f");
  return has;
#else
  return false;
#endif
}

// One propagation step for the image rows [begin, end) of the flattened B x H rows: dst from src, one
// neighbour at a time along the row.
void PropagateRows(const PropagationProblem& pr, const float* src, float* dst, int64_t begin, int64_t end) {
  const int64_t H = pr.H, W = pr.W;
  // 32-bit gather offsets.
  const bool avx512 = HasAvx512() && H * W < (int64_t{1} << 31);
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
#if defined(__x86_64__) && defined(__GNUC__)
      if (avx512) {
        PropagateNeighbourAvx512(pr.pos_x + off, pr.pos_y + off, pr.affinity + off, image, acc, H, W);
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

// Backward of one propagation step (PropagateRows) for rows [begin, end): with g_u = the gradient of the
// step's output before the sparse reset (0 at reset pixels), accumulates the gradients of centre,
// affinity and the neighbour positions, writes centre * g_u (the own-pixel part of the input's gradient)
// to grad_src and adds the bilinear taps' parts, which land on arbitrary pixels, to `scatter` (one
// buffer per thread, summed afterwards). Border padding: a clamped coordinate passes no gradient (as
// grid_sample's), and at the last row / column the missing tap gives a one-sided 0 slope.
struct PropagationGradProblem {
  PropagationProblem fwd;
  const float* grad_out;  // gradient of the step's output (after the reset)
  float* grad_affinity;   // B x 8 x H x W, accumulated
  float* grad_centre;     // B x 1 x H x W, accumulated
  float* grad_pos_x;      // B x 8 x H x W, accumulated
  float* grad_pos_y;
};

// One neighbour of one row of PropagateRowsBackward, pixels [begin, W). Clamped as the forward
// (PropagateNeighbourScalar); a clamped coordinate passes no position gradient.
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

#if defined(__x86_64__) && defined(__GNUC__)
// The same, 16 pixels at a time with AVX-512 gathers; only the scatter into image_grad (whose taps of
// neighbouring pixels collide) stays scalar, lane by lane in the scalar loop's order.
__attribute__((target("avx512f"))) void PropagateNeighbourBackwardAvx512(const NeighbourGradRow& r, int64_t H,
                                                                         int64_t W) {
  const __m512 zero = _mm512_setzero_ps(), one = _mm512_set1_ps(1.0f);
  const __m512 x_max = _mm512_set1_ps(static_cast<float>(W - 1)), y_max = _mm512_set1_ps(static_cast<float>(H - 1));
  alignas(64) int32_t index[4][16];
  alignas(64) float value[4][16];
  int64_t x = 0;
  for (; x + 16 <= W; x += 16) {
    const __m512 gu = _mm512_loadu_ps(r.gu + x);
    const __mmask16 live = _mm512_cmp_ps_mask(gu, zero, _CMP_NEQ_UQ);
    if (live == 0) continue;
    const __m512 sx = _mm512_loadu_ps(r.pos_x + x), sy = _mm512_loadu_ps(r.pos_y + x);
    const __mmask16 inside_x = _mm512_cmp_ps_mask(sx, zero, _CMP_GE_OQ) & _mm512_cmp_ps_mask(sx, x_max, _CMP_LE_OQ);
    const __mmask16 inside_y = _mm512_cmp_ps_mask(sy, zero, _CMP_GE_OQ) & _mm512_cmp_ps_mask(sy, y_max, _CMP_LE_OQ);
    const Taps16 t = LocateTaps16(sx, sy, H, W);
    const __m512i i00 = t.i00, i01 = t.i01, i10 = t.i10, i11 = t.i11;
    const __m512 tx = t.tx, ty = t.ty;
    const __m512 ux = _mm512_sub_ps(one, tx), uy = _mm512_sub_ps(one, ty);
    const __m512 v00 = _mm512_i32gather_ps(i00, r.image, 4), v01 = _mm512_i32gather_ps(i01, r.image, 4);
    const __m512 v10 = _mm512_i32gather_ps(i10, r.image, 4), v11 = _mm512_i32gather_ps(i11, r.image, 4);
    const __m512 top = _mm512_add_ps(_mm512_mul_ps(ux, v00), _mm512_mul_ps(tx, v01));
    const __m512 bottom = _mm512_add_ps(_mm512_mul_ps(ux, v10), _mm512_mul_ps(tx, v11));
    const __m512 ga = _mm512_mul_ps(gu, _mm512_loadu_ps(r.affinity + x));
    const __m512 sample = _mm512_add_ps(_mm512_mul_ps(uy, top), _mm512_mul_ps(ty, bottom));
    const __m512 ga_old = _mm512_loadu_ps(r.ga_out + x);
    _mm512_storeu_ps(r.ga_out + x, _mm512_mask_add_ps(ga_old, live, ga_old, _mm512_mul_ps(gu, sample)));
    const __m512 slope_x = _mm512_add_ps(_mm512_mul_ps(uy, _mm512_sub_ps(v01, v00)), _mm512_mul_ps(ty, _mm512_sub_ps(v11, v10)));
    const __m512 gpx_old = _mm512_loadu_ps(r.gpx + x), gpy_old = _mm512_loadu_ps(r.gpy + x);
    _mm512_storeu_ps(r.gpx + x, _mm512_mask_add_ps(gpx_old, live & inside_x, gpx_old, _mm512_mul_ps(ga, slope_x)));
    _mm512_storeu_ps(r.gpy + x, _mm512_mask_add_ps(gpy_old, live & inside_y, gpy_old,
                                                   _mm512_mul_ps(ga, _mm512_sub_ps(bottom, top))));
    _mm512_store_si512(index[0], i00);
    _mm512_store_si512(index[1], i01);
    _mm512_store_si512(index[2], i10);
    _mm512_store_si512(index[3], i11);
    _mm512_store_ps(value[0], _mm512_mul_ps(_mm512_mul_ps(ga, ux), uy));
    _mm512_store_ps(value[1], _mm512_mul_ps(_mm512_mul_ps(ga, tx), uy));
    _mm512_store_ps(value[2], _mm512_mul_ps(_mm512_mul_ps(ga, ux), ty));
    _mm512_store_ps(value[3], _mm512_mul_ps(_mm512_mul_ps(ga, tx), ty));
    for (int lane = 0; lane < 16; ++lane) {
      if (!((live >> lane) & 1)) continue;
      for (int c = 0; c < 4; ++c) r.image_grad[index[c][lane]] += value[c][lane];
    }
  }
  PropagateNeighbourBackwardScalar(r, x, H, W);
}
#endif

RAYFUSION_CPU_CLONES void PropagateRowsBackward(const PropagationGradProblem& g, const float* src, float* grad_src,
                                                float* scatter, int64_t begin, int64_t end) {
  const PropagationProblem& pr = g.fwd;
  const int64_t H = pr.H, W = pr.W;
  const bool avx512 = HasAvx512() && H * W < (int64_t{1} << 31);  // 32-bit gather offsets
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
#if defined(__x86_64__) && defined(__GNUC__)
      if (avx512) {
        PropagateNeighbourBackwardAvx512(r, H, W);
        continue;
      }
#endif
      PropagateNeighbourBackwardScalar(r, 0, H, W);
    }
  }
}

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

// The gradient through the activation (ELU alpha 1 or ReLU) for the output gradient g, read off the
// activation's output y: 1 where y > 0, else y + 1 (ELU) or 0 (ReLU).
template <bool kElu>
inline __attribute__((always_inline)) float ActivationGrad(float g, float y) {
  return y > 0.0f ? g : (kElu ? g * (y + 1.0f) : 0.0f);
}

// Per-channel sums over pixels [begin, end) of a pixels x C row-major map (channels-last), for
// BatchNormActivation: of (x - shift) and its square (forward), or of g' and g' * (x - shift) with
// g' = grad_y times the activation's derivative read off y (backward, grad_y non-null). Float partial sums
// per block of kSumBlock pixels, added in double, so that a million pixels do not lose digits.
constexpr int64_t kSumBlock = 256;

template <bool kBackward, bool kElu>
RAYFUSION_CPU_CLONES void ChannelSums(const float* x, const float* grad_y, const float* y, const float* shift,
                                      int64_t C, int64_t begin, int64_t end, double* sum_a, double* sum_b) {
  std::vector<float> a(static_cast<size_t>(C)), b(static_cast<size_t>(C));
  for (int64_t block = begin; block < end; block += kSumBlock) {
    std::fill(a.begin(), a.end(), 0.0f);
    std::fill(b.begin(), b.end(), 0.0f);
    for (int64_t p = block; p < std::min(end, block + kSumBlock); ++p) {
      const float* xp = x + p * C;
      if constexpr (kBackward) {
        const float* gp = grad_y + p * C;
        const float* yp = y + p * C;
        for (int64_t c = 0; c < C; ++c) {
          const float g = ActivationGrad<kElu>(gp[c], yp[c]);
          a[c] += g;
          b[c] += g * (xp[c] - shift[c]);
        }
      } else {
        for (int64_t c = 0; c < C; ++c) {
          const float d = xp[c] - shift[c];
          a[c] += d;
          b[c] += d * d;
        }
      }
    }
    for (int64_t c = 0; c < C; ++c) {
      sum_a[c] += a[c];
      sum_b[c] += b[c];
    }
  }
}

// y = act(x * scale + offset) per channel over pixels [begin, end).
template <bool kElu>
RAYFUSION_CPU_CLONES void NormActivateRows(const float* x, const float* scale, const float* offset, int64_t C,
                                           int64_t begin, int64_t end, float* y) {
  for (int64_t p = begin; p < end; ++p) {
    const float* xp = x + p * C;
    float* yp = y + p * C;
    for (int64_t c = 0; c < C; ++c) {
      const float z = xp[c] * scale[c] + offset[c];
      yp[c] = kElu ? Elu(z) : (z > 0.0f ? z : 0.0f);
    }
  }
}

// grad_x = (g' - mean(g') - (x - mean) * k) * gain per channel, g' as in ChannelSums, over [begin, end).
template <bool kElu>
RAYFUSION_CPU_CLONES void NormActivateBackwardRows(const float* x, const float* grad_y, const float* y,
                                                   const float* mean, const float* mean_g, const float* k,
                                                   const float* gain, int64_t C, int64_t begin, int64_t end,
                                                   float* grad_x) {
  for (int64_t p = begin; p < end; ++p) {
    const float* xp = x + p * C;
    const float* gp = grad_y + p * C;
    const float* yp = y + p * C;
    float* op = grad_x + p * C;
    for (int64_t c = 0; c < C; ++c) {
      const float g = ActivationGrad<kElu>(gp[c], yp[c]);
      op[c] = (g - mean_g[c] - (xp[c] - mean[c]) * k[c]) * gain[c];
    }
  }
}

// Runs fn(begin, end, thread's double accumulators sum_a, sum_b) over pixels and returns the per-channel
// totals (2 x C, double) summed over threads in thread order.
template <typename Fn>
torch::Tensor ParallelChannelSums(int64_t pixels, int64_t C, Fn&& fn) {
  const int threads = std::max(1, at::get_num_threads());
  std::vector<double> partial(static_cast<size_t>(threads * 2 * C), 0.0);
  at::parallel_for(0, pixels, 1024, [&](int64_t begin, int64_t end) {
    const int tid = at::get_thread_num();
    RAYFUSION_CHECK(tid >= 0 && tid < threads, "BatchNorm kernel: thread ", tid, " of ", threads);
    double* mine = partial.data() + static_cast<size_t>(tid * 2 * C);
    fn(begin, end, mine, mine + C);
  });
  torch::Tensor total = torch::zeros({2, C}, torch::kFloat64);
  double* t = total.data_ptr<double>();
  for (int th = 0; th < threads; ++th) {
    for (int64_t i = 0; i < 2 * C; ++i) t[i] += partial[static_cast<size_t>(th * 2 * C + i)];
  }
  return total;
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

namespace {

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

}  // namespace

torch::Tensor NLSPNPropagateCpu(const torch::Tensor& depth_m, const torch::Tensor& affinity, const torch::Tensor& centre,
                                const torch::Tensor& pos_x, const torch::Tensor& pos_y, const torch::Tensor& sparse_depth_m,
                                int64_t iterations, torch::Tensor* iterates) {
  CheckPropagationShapes("NLSPN kernel", depth_m, affinity, centre, pos_x, pos_y, sparse_depth_m);
  const std::vector<c10::IValue> profiled_inputs = {affinity};
  RECORD_FUNCTION("rayfusion::nlspn_propagate", profiled_inputs);
  const int64_t B = depth_m.size(0), H = depth_m.size(2), W = depth_m.size(3);
  const torch::Tensor a = affinity.contiguous(), c = centre.contiguous(), px = pos_x.contiguous(), py = pos_y.contiguous();
  const torch::Tensor sparse = sparse_depth_m.defined() ? sparse_depth_m.contiguous() : torch::Tensor();
  const PropagationProblem problem{a.data_ptr<float>(), c.data_ptr<float>(), px.data_ptr<float>(), py.data_ptr<float>(),
                                   sparse.defined() ? sparse.data_ptr<float>() : nullptr, H, W};
  // With `iterates`, every step's input is kept (iterations x B x 1 x H x W) for the backward pass.
  torch::Tensor current = depth_m.contiguous().clone(), next = torch::empty_like(current);
  if (iterates) *iterates = torch::empty({iterations, B, 1, H, W}, current.options());
  for (int64_t it = 0; it < iterations; ++it) {
    if (iterates) iterates->select(0, it).copy_(current);
    const float* src = current.data_ptr<float>();
    float* dst = next.data_ptr<float>();
    at::parallel_for(0, B * H, 8, [&](int64_t begin, int64_t end) { PropagateRows(problem, src, dst, begin, end); });
    std::swap(current, next);
  }
  return current;
}

NLSPNPropagationGrads NLSPNPropagateBackwardCpu(const torch::Tensor& iterates, const torch::Tensor& affinity,
                                                const torch::Tensor& centre, const torch::Tensor& pos_x,
                                                const torch::Tensor& pos_y, const torch::Tensor& sparse_depth_m,
                                                const torch::Tensor& grad_out) {
  RAYFUSION_CHECK(iterates.dim() == 5 && iterates.size(0) >= 1, "NLSPN backward kernel: expected the iterations x B x "
                  "1 x H x W steps' inputs, got ", iterates.sizes());
  CheckPropagationShapes("NLSPN backward kernel", iterates.select(0, 0), affinity, centre, pos_x, pos_y,
                         sparse_depth_m);
  RAYFUSION_CHECK(grad_out.sizes() == centre.sizes(), "NLSPN backward kernel: output gradient must be ",
                  centre.sizes(), ", got ", grad_out.sizes());
  const std::vector<c10::IValue> profiled_inputs = {affinity};
  RECORD_FUNCTION("rayfusion::nlspn_propagate_backward", profiled_inputs);
  const int64_t T = iterates.size(0), B = centre.size(0), H = centre.size(2), W = centre.size(3), N = B * H * W;
  const torch::Tensor steps = iterates.contiguous();
  const torch::Tensor a = affinity.contiguous(), c = centre.contiguous(), px = pos_x.contiguous(), py = pos_y.contiguous();
  const torch::Tensor sparse = sparse_depth_m.defined() ? sparse_depth_m.contiguous() : torch::Tensor();
  NLSPNPropagationGrads grads{torch::Tensor(), torch::zeros_like(a), torch::zeros_like(c), torch::zeros_like(px),
                              torch::zeros_like(py)};
  torch::Tensor grad = grad_out.to(torch::kFloat32).contiguous().clone(), grad_src = torch::empty_like(grad);
  // One scatter buffer per thread: a tap's gradient lands on whichever pixel the offset points at.
  const int threads = std::max(1, at::get_num_threads());
  torch::Tensor scatter = torch::empty({threads, N}, grad.options());
  const PropagationGradProblem problem{
      {a.data_ptr<float>(), c.data_ptr<float>(), px.data_ptr<float>(), py.data_ptr<float>(),
       sparse.defined() ? sparse.data_ptr<float>() : nullptr, H, W},
      grad.data_ptr<float>(), grads.affinity.data_ptr<float>(), grads.centre.data_ptr<float>(),
      grads.pos_x.data_ptr<float>(), grads.pos_y.data_ptr<float>()};
  for (int64_t it = T - 1; it >= 0; --it) {
    scatter.zero_();
    const float* src = steps.data_ptr<float>() + it * N;
    float* gs = grad_src.data_ptr<float>();
    float* sc = scatter.data_ptr<float>();
    at::parallel_for(0, B * H, 8, [&](int64_t begin, int64_t end) {
      const int tid = at::get_thread_num();
      RAYFUSION_CHECK(tid >= 0 && tid < threads, "NLSPN backward kernel: thread ", tid, " of ", threads);
      PropagateRowsBackward(problem, src, gs, sc + tid * N, begin, end);
    });
    torch::add_out(grad, grad_src, scatter.sum(0).view_as(grad));  // grad aliases problem.grad_out
  }
  grads.depth = grad;
  return grads;
}

BatchNormActivationResult BatchNormActivationCpu(const torch::Tensor& x_in, const torch::Tensor& weight,
                                                 const torch::Tensor& bias, double eps, NormActivation activation) {
  RAYFUSION_CHECK(x_in.dim() == 4 && x_in.scalar_type() == torch::kFloat32 && weight.numel() == x_in.size(1) &&
                      bias.numel() == x_in.size(1) && x_in.numel() > x_in.size(1),
                  "BatchNorm kernel: expected a float N x C x H x W input with more than one value per channel "
                  "and C weights and biases, got ", x_in.sizes(), ", ", weight.sizes(), ", ", bias.sizes());
  const std::vector<c10::IValue> profiled_inputs = {x_in};
  RECORD_FUNCTION("rayfusion::batch_norm_activation", profiled_inputs);
  const torch::Tensor x = ChannelsLastFloat(x_in);
  const int64_t C = x.size(1), pixels = x.numel() / C;
  const float* xp = x.data_ptr<float>();
  // Sums of x - x[first pixel]: a shift inside the data keeps E[d^2] - E[d]^2 from cancelling.
  const std::vector<float> shift(xp, xp + C);
  const torch::Tensor sums = ParallelChannelSums(pixels, C, [&](int64_t begin, int64_t end, double* sa, double* sb) {
    ChannelSums<false, false>(xp, nullptr, nullptr, shift.data(), C, begin, end, sa, sb);
  });
  const double* s = sums.data_ptr<double>();
  torch::Tensor mean = torch::empty({C}, x.options()), invstd = torch::empty({C}, x.options());
  torch::Tensor var = torch::empty({C}, x.options());
  std::vector<float> scale(static_cast<size_t>(C)), offset(static_cast<size_t>(C));
  const torch::Tensor w = weight.to(torch::kFloat32).contiguous(), b = bias.to(torch::kFloat32).contiguous();
  for (int64_t c = 0; c < C; ++c) {
    const double m = s[c] / static_cast<double>(pixels);
    const double v = std::max(0.0, s[C + c] / static_cast<double>(pixels) - m * m);
    const double inv = 1.0 / std::sqrt(v + eps);
    mean.data_ptr<float>()[c] = static_cast<float>(shift[static_cast<size_t>(c)] + m);
    var.data_ptr<float>()[c] = static_cast<float>(v);
    invstd.data_ptr<float>()[c] = static_cast<float>(inv);
    scale[static_cast<size_t>(c)] = static_cast<float>(w.data_ptr<float>()[c] * inv);
    offset[static_cast<size_t>(c)] =
        static_cast<float>(b.data_ptr<float>()[c] - (shift[static_cast<size_t>(c)] + m) * w.data_ptr<float>()[c] * inv);
  }
  torch::Tensor y = torch::empty_like(x);
  float* yp = y.data_ptr<float>();
  at::parallel_for(0, pixels, 1024, [&](int64_t begin, int64_t end) {
    if (activation == NormActivation::kElu) {
      NormActivateRows<true>(xp, scale.data(), offset.data(), C, begin, end, yp);
    } else {
      NormActivateRows<false>(xp, scale.data(), offset.data(), C, begin, end, yp);
    }
  });
  return {y, mean, invstd, var};
}

BatchNormActivationGrads BatchNormActivationBackwardCpu(const torch::Tensor& grad_y_in, const torch::Tensor& x_in,
                                                        const torch::Tensor& y_in, const torch::Tensor& mean_in,
                                                        const torch::Tensor& invstd_in, const torch::Tensor& weight,
                                                        NormActivation activation) {
  RAYFUSION_CHECK(x_in.dim() == 4 && grad_y_in.sizes() == x_in.sizes() && y_in.sizes() == x_in.sizes() &&
                      mean_in.numel() == x_in.size(1) && invstd_in.numel() == x_in.size(1) &&
                      weight.numel() == x_in.size(1),
                  "BatchNorm backward kernel: gradient ", grad_y_in.sizes(), ", input ", x_in.sizes(), ", output ",
                  y_in.sizes(), " and ", mean_in.numel(), " channel statistics do not match");
  const std::vector<c10::IValue> profiled_inputs = {grad_y_in};
  RECORD_FUNCTION("rayfusion::batch_norm_activation_backward", profiled_inputs);
  const torch::Tensor x = ChannelsLastFloat(x_in), y = ChannelsLastFloat(y_in), grad_y = ChannelsLastFloat(grad_y_in);
  const torch::Tensor mean = mean_in.to(torch::kFloat32).contiguous(), invstd = invstd_in.to(torch::kFloat32).contiguous();
  const torch::Tensor w = weight.to(torch::kFloat32).contiguous();
  const int64_t C = x.size(1), pixels = x.numel() / C;
  const float *xp = x.data_ptr<float>(), *yp = y.data_ptr<float>(), *gp = grad_y.data_ptr<float>();
  const float* mp = mean.data_ptr<float>();
  const bool elu = activation == NormActivation::kElu;
  const torch::Tensor sums = ParallelChannelSums(pixels, C, [&](int64_t begin, int64_t end, double* sa, double* sb) {
    if (elu) {
      ChannelSums<true, true>(xp, gp, yp, mp, C, begin, end, sa, sb);
    } else {
      ChannelSums<true, false>(xp, gp, yp, mp, C, begin, end, sa, sb);
    }
  });
  const double* s = sums.data_ptr<double>();  // sum g', sum g' (x - mean)
  torch::Tensor grad_weight = torch::empty({C}, x.options()), grad_bias = torch::empty({C}, x.options());
  std::vector<float> mean_g(static_cast<size_t>(C)), k(static_cast<size_t>(C)), gain(static_cast<size_t>(C));
  for (int64_t c = 0; c < C; ++c) {
    const double inv = invstd.data_ptr<float>()[c];
    grad_bias.data_ptr<float>()[c] = static_cast<float>(s[c]);
    grad_weight.data_ptr<float>()[c] = static_cast<float>(s[C + c] * inv);
    mean_g[static_cast<size_t>(c)] = static_cast<float>(s[c] / static_cast<double>(pixels));
    k[static_cast<size_t>(c)] = static_cast<float>(s[C + c] / static_cast<double>(pixels) * inv * inv);
    gain[static_cast<size_t>(c)] = static_cast<float>(inv * w.data_ptr<float>()[c]);
  }
  torch::Tensor grad_x = torch::empty_like(x);
  float* op = grad_x.data_ptr<float>();
  at::parallel_for(0, pixels, 1024, [&](int64_t begin, int64_t end) {
    if (elu) {
      NormActivateBackwardRows<true>(xp, gp, yp, mp, mean_g.data(), k.data(), gain.data(), C, begin, end, op);
    } else {
      NormActivateBackwardRows<false>(xp, gp, yp, mp, mean_g.data(), k.data(), gain.data(), C, begin, end, op);
    }
  });
  return {grad_x, grad_weight, grad_bias};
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
