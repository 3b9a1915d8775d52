#include "models/cpu_kernels.h"

#include <ATen/Parallel.h>
#include <ATen/record_function.h>
#include <torch/csrc/jit/frontend/tracer.h>

#include <algorithm>
#if defined(__x86_64__)
#include <immintrin.h>
#endif
#include <array>
#include <cmath>
#include <vector>

#include "core/error.h"
#include "models/cpu_kernel_math.h"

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

// T: float, or uint16_t for bf16 (raw bits; only the blocked forward kernel reads and writes bf16).
template <typename T>
struct AttentionProblemOf {
  const T* q;
  const T* k;
  const T* v;
  const bool* mask;  // null = no mask
  T* out;
  int64_t Dq, Dk, P, C, heads;
  float scale;
};
using AttentionProblem = AttentionProblemOf<float>;

// The softmax of key-major scores st[j * Dq + i] over the keys j, for every query i at once (vectorised
// over the queries): st becomes exp(score - max) and inv_sum the reciprocal of each query's sum, so the
// weights are st[j * Dq + i] * inv_sum[i]. Shared by the scalar forward and backward kernels.
inline __attribute__((always_inline)) void ExpScoresKeyMajor(float* st, int64_t Dq, int64_t Dk, float* mx,
                                                             float* inv_sum) {
  for (int64_t i = 0; i < Dq; ++i) mx[i] = st[i];
  for (int64_t j = 1; j < Dk; ++j)
    for (int64_t i = 0; i < Dq; ++i) mx[i] = st[j * Dq + i] > mx[i] ? st[j * Dq + i] : mx[i];
  for (int64_t j = 0; j < Dk; ++j)
    for (int64_t i = 0; i < Dq; ++i) st[j * Dq + i] = ExpNonPositive(st[j * Dq + i] - mx[i]);
  for (int64_t i = 0; i < Dq; ++i) inv_sum[i] = 0.0f;
  for (int64_t j = 0; j < Dk; ++j)
    for (int64_t i = 0; i < Dq; ++i) inv_sum[i] += st[j * Dq + i];
  for (int64_t i = 0; i < Dq; ++i) inv_sum[i] = 1.0f / inv_sum[i];
}

// Any shape (the blocked kernel below takes the common ones): rays [begin, end) of the flattened B x P
// rays, one at a time.
RAYFUSION_CPU_CLONES void AttentionRays(const AttentionProblem& pr, int64_t begin, int64_t end) {
  const int64_t Dq = pr.Dq, Dk = pr.Dk, P = pr.P, C = pr.C, dh = C / pr.heads;
  const int64_t token_stride = P * C;  // between the planes of one ray in the B x D x P x C tensors
  constexpr int64_t kMaxTokens = kMaxAttentionTokens, kMaxHead = kMaxAttentionHeadChannels;
  float qt[kMaxHead * kMaxTokens];   // one head's scaled queries, transposed: dh x Dq
  float st[kMaxTokens * kMaxTokens];  // scores, then weights: Dk x Dq
  float mx[kMaxTokens], sum[kMaxTokens];
  float bias[kMaxTokens];  // 0 or -1e9 per key (the mask)
  // Each ray's tokens are first copied to contiguous local rows. Why: in the B x D x P x C tensors one
  // ray's D tokens lie P C floats apart, a multiple of 4 KiB, so reading them in place maps them all to
  // the same L1 cache set and every access misses (measured: 5x slower).
  std::vector<float> local(static_cast<size_t>((2 * Dq + 2 * Dk) * C));
  float* ql = local.data();
  float* kl = ql + Dq * C;
  float* vl = kl + Dk * C;
  float* ol = vl + Dk * C;
  for (int64_t ray = begin; ray < end; ++ray) {
    const int64_t b = ray / P, p = ray % P;
    const float* qn = pr.q + (b * Dq * P + p) * C;
    const float* kn = pr.k + (b * Dk * P + p) * C;
    const float* vn = pr.v + (b * Dk * P + p) * C;
    float* on = pr.out + (b * Dq * P + p) * C;
    for (int64_t i = 0; i < Dq; ++i) std::copy(qn + i * token_stride, qn + i * token_stride + C, ql + i * C);
    for (int64_t j = 0; j < Dk; ++j) {
      std::copy(kn + j * token_stride, kn + j * token_stride + C, kl + j * C);
      std::copy(vn + j * token_stride, vn + j * token_stride + C, vl + j * C);
    }
    if (pr.mask) {
      const bool* mn = pr.mask + b * Dk * P + p;  // key j at mn[j * P]
      for (int64_t j = 0; j < Dk; ++j) bias[j] = mn[j * P] ? 0.0f : -1e9f;
    }
    // Per head, all Dq queries at once with the scores stored key-major (st[j][i]): the max, the sum
    // and the weighted sum of values then run across the queries in vector lanes instead of as 16-step
    // dependency chains per query (which made this loop latency-bound, ~5x slower).
    for (int64_t h = 0; h < pr.heads; ++h) {
      const int64_t c0 = h * dh;
      for (int64_t i = 0; i < Dq; ++i)
        for (int64_t c = 0; c < dh; ++c) qt[c * Dq + i] = ql[i * C + c0 + c] * pr.scale;
      for (int64_t j = 0; j < Dk; ++j) {
        float* sj = st + j * Dq;
        for (int64_t i = 0; i < Dq; ++i) sj[i] = 0.0f;
        for (int64_t c = 0; c < dh; ++c) {  // vectorises over the queries i
          const float kc = kl[j * C + c0 + c];
          const float* qc = qt + c * Dq;
          for (int64_t i = 0; i < Dq; ++i) sj[i] += kc * qc[i];
        }
        // A masked key's score is -1e9 (as masked_fill in the torch path), not score - 1e9.
        if (pr.mask && bias[j] != 0.0f)
          for (int64_t i = 0; i < Dq; ++i) sj[i] = bias[j];
      }
      ExpScoresKeyMajor(st, Dq, Dk, mx, sum);
      for (int64_t i = 0; i < Dq; ++i)
        for (int64_t c = 0; c < dh; ++c) ol[i * C + c0 + c] = 0.0f;
      for (int64_t j = 0; j < Dk; ++j) {
        const float* vj = vl + j * C + c0;
        for (int64_t i = 0; i < Dq; ++i) {  // independent accumulators per query; vectorises over c
          const float w = st[j * Dq + i] * sum[i];
          float* oi = ol + i * C + c0;
          for (int64_t c = 0; c < dh; ++c) oi[c] += w * vj[c];
        }
      }
    }
    for (int64_t i = 0; i < Dq; ++i) std::copy(ol + i * C, ol + (i + 1) * C, on + i * token_stride);
  }
}

// Gradients of AttentionRays' output for rays [begin, end): with S = scale q k^T (masked keys -1e9),
// A = softmax_j(S) and O = A v, given dO: dv = A^T dO, dA = dO v^T, dS = A (dA - rowsum(A dA)), dq =
// scale dS k, dk = scale dS^T q; masked keys get no score gradient (their score is a constant, as
// masked_fill's). Recomputes S and A per ray instead of keeping B x P x heads x Dq x Dk weights.
struct AttentionGradProblem {
  AttentionProblem fwd;  // fwd.out = dO (read)
  float* dq;
  float* dk;
  float* dv;
};

RAYFUSION_CPU_CLONES void AttentionRaysBackward(const AttentionGradProblem& g, int64_t begin, int64_t end) {
  const AttentionProblem& pr = g.fwd;
  const int64_t Dq = pr.Dq, Dk = pr.Dk, P = pr.P, C = pr.C, dh = C / pr.heads;
  const int64_t token_stride = P * C;
  constexpr int64_t kMaxTokens = kMaxAttentionTokens, kMaxHead = kMaxAttentionHeadChannels;
  float qt[kMaxHead * kMaxTokens];    // one head's scaled queries, transposed: dh x Dq
  float gt[kMaxHead * kMaxTokens];    // one head's output gradients, transposed: dh x Dq
  float at[kMaxTokens * kMaxTokens];  // weights A, key-major: Dk x Dq
  float dst[kMaxTokens * kMaxTokens];  // dA, then dS (times scale), key-major
  float mx[kMaxTokens], sum[kMaxTokens], delta[kMaxTokens];
  bool masked[kMaxTokens];
  // Contiguous local rows, as in AttentionRays (the tokens of a ray lie 4 KiB-multiples apart).
  std::vector<float> local(static_cast<size_t>((4 * Dq + 5 * Dk) * C));
  float* ql = local.data();
  float* kl = ql + Dq * C;
  float* vl = kl + Dk * C;
  float* gl = vl + Dk * C;
  float* dql = gl + Dq * C;
  float* dkl = dql + Dq * C;
  float* dvl = dkl + Dk * C;
  for (int64_t ray = begin; ray < end; ++ray) {
    const int64_t b = ray / P, p = ray % P;
    const int64_t q_off = (b * Dq * P + p) * C, k_off = (b * Dk * P + p) * C;
    for (int64_t i = 0; i < Dq; ++i) {
      std::copy(pr.q + q_off + i * token_stride, pr.q + q_off + i * token_stride + C, ql + i * C);
      std::copy(pr.out + q_off + i * token_stride, pr.out + q_off + i * token_stride + C, gl + i * C);
    }
    for (int64_t j = 0; j < Dk; ++j) {
      std::copy(pr.k + k_off + j * token_stride, pr.k + k_off + j * token_stride + C, kl + j * C);
      std::copy(pr.v + k_off + j * token_stride, pr.v + k_off + j * token_stride + C, vl + j * C);
      masked[j] = pr.mask && !pr.mask[b * Dk * P + j * P + p];
    }
    std::fill(dql, dql + (Dq + 2 * Dk) * C, 0.0f);
    for (int64_t h = 0; h < pr.heads; ++h) {
      const int64_t c0 = h * dh;
      for (int64_t i = 0; i < Dq; ++i)
        for (int64_t c = 0; c < dh; ++c) {
          qt[c * Dq + i] = ql[i * C + c0 + c] * pr.scale;
          gt[c * Dq + i] = gl[i * C + c0 + c];
        }
      // Scores and dA = dO v^T, key-major, vectorised over the queries.
      for (int64_t j = 0; j < Dk; ++j) {
        float* aj = at + j * Dq;
        float* dj = dst + j * Dq;
        for (int64_t i = 0; i < Dq; ++i) aj[i] = 0.0f, dj[i] = 0.0f;
        for (int64_t c = 0; c < dh; ++c) {
          const float kc = kl[j * C + c0 + c], vc = vl[j * C + c0 + c];
          const float* qc = qt + c * Dq;
          const float* gc = gt + c * Dq;
          for (int64_t i = 0; i < Dq; ++i) aj[i] += kc * qc[i], dj[i] += vc * gc[i];
        }
        if (masked[j])
          for (int64_t i = 0; i < Dq; ++i) aj[i] = -1e9f;
      }
      ExpScoresKeyMajor(at, Dq, Dk, mx, sum);
      for (int64_t i = 0; i < Dq; ++i) delta[i] = 0.0f;
      for (int64_t j = 0; j < Dk; ++j)
        for (int64_t i = 0; i < Dq; ++i) {
          at[j * Dq + i] *= sum[i];
          delta[i] += at[j * Dq + i] * dst[j * Dq + i];
        }
      for (int64_t j = 0; j < Dk; ++j) {
        const float keep = masked[j] ? 0.0f : pr.scale;
        for (int64_t i = 0; i < Dq; ++i) dst[j * Dq + i] = at[j * Dq + i] * (dst[j * Dq + i] - delta[i]) * keep;
      }
      // dv_j = sum_i A_ij dO_i, dk_j = sum_i dS_ij q_i, dq_i = sum_j dS_ij k_j (vectorised over channels).
      for (int64_t j = 0; j < Dk; ++j) {
        float* dvj = dvl + j * C + c0;
        float* dkj = dkl + j * C + c0;
        const float* kj = kl + j * C + c0;
        for (int64_t i = 0; i < Dq; ++i) {
          const float a = at[j * Dq + i], ds = dst[j * Dq + i];
          const float* gi = gl + i * C + c0;
          const float* qi = ql + i * C + c0;
          float* dqi = dql + i * C + c0;
          for (int64_t c = 0; c < dh; ++c) {
            dvj[c] += a * gi[c];
            dkj[c] += ds * qi[c];
            dqi[c] += ds * kj[c];
          }
        }
      }
    }
    for (int64_t i = 0; i < Dq; ++i) std::copy(dql + i * C, dql + (i + 1) * C, g.dq + q_off + i * token_stride);
    for (int64_t j = 0; j < Dk; ++j) {
      std::copy(dkl + j * C, dkl + (j + 1) * C, g.dk + k_off + j * token_stride);
      std::copy(dvl + j * C, dvl + (j + 1) * C, g.dv + k_off + j * token_stride);
    }
  }
}

// The common shapes (Dq = Dk = D of 8, 16 or 32, C / heads = 8) run kRayLanes rays at a time with one ray
// per vector lane. Why: per ray the work is tiny (a 16 x 16 x 8 product per head) and every reduction
// (scores over channels, max and sum over keys) runs across lanes for free, with no horizontal sums, and
// one query's scores and output stay in registers. A block reads each plane's kRayLanes x C floats as one
// contiguous run instead of D strided tokens per ray. GCC's vector extension compiles VecF to one zmm
// (AVX-512), two ymm (AVX2) or four xmm registers in the target_clones variants.
constexpr int64_t kRayLanes = 16;
typedef float VecF __attribute__((vector_size(kRayLanes * sizeof(float))));
typedef int32_t VecI __attribute__((vector_size(kRayLanes * sizeof(int32_t))));

// ExpNonPositive on every lane (same constants, same result per lane).
inline __attribute__((always_inline)) VecF ExpNonPositive(VecF x) {
  const VecF lowest = VecF{} - 87.0f;
  VecF n;
  const VecF p = ExpReduced(x < lowest ? lowest : x, n);
  const VecI bits = (__builtin_convertvector(n, VecI) + 127) << 23;
  return p * __builtin_bit_cast(VecF, bits);
}

inline VecF LoadVec(const float* p) {
  VecF x;
  __builtin_memcpy(&x, p, sizeof(x));
  return x;
}

// A vector of bf16 values (raw bits, VU16) as floats (VF), and floats as bf16: round to nearest even, NaN
// to the canonical quiet NaN (as cpu_math::Bf16Of). For any lane count; VU32 is the matching uint32_t
// vector.
template <typename VF, typename VU32, typename VU16>
inline __attribute__((always_inline)) VF WidenBf16(VU16 h) {
  return __builtin_bit_cast(VF, __builtin_convertvector(h, VU32) << 16);
}
template <typename VU32, typename VU16, typename VF>
inline __attribute__((always_inline)) VU16 NarrowToBf16(VF x) {
  const VU32 bits = cpu_math::RoundedBf16Bits(__builtin_bit_cast(VU32, x));
  return __builtin_convertvector(x == x ? bits : VU32{} + 0x7FC0u, VU16);
}

// kRayLanes bf16 values (raw bits) as floats, and floats stored as either: for kernels written for both.
typedef uint16_t VecU16 __attribute__((vector_size(kRayLanes * sizeof(uint16_t))));
typedef uint32_t VecU32 __attribute__((vector_size(kRayLanes * sizeof(uint32_t))));
inline VecF LoadVec(const uint16_t* p) {
  VecU16 h;
  __builtin_memcpy(&h, p, sizeof(h));
  return WidenBf16<VecF, VecU32>(h);
}
inline void StoreVec(VecF x, float* p) { __builtin_memcpy(p, &x, sizeof(x)); }
inline void StoreVec(VecF x, uint16_t* p) {
  const VecU16 h = NarrowToBf16<VecU32, VecU16>(x);
  __builtin_memcpy(p, &h, sizeof(h));
}

// One head's 8 channels of 16 rays (row r at src + r * stride) into [channel][ray] lanes, times factor,
// and back: 16 half-vector loads, 8 concatenations and 24 two-vector shuffles instead of 128 scalar
// moves (the scalar transposes took about half of the blocked kernels' time). Each shuffle stage swaps
// one bit of the vector index with one bit of the lane index; with [ray k | ray k + 8] as vector k, the
// three stages leave channel c in vector c with ray r in lane r. The stages are involutions, so the
// scatter runs them in reverse order.
typedef float VecF8 __attribute__((vector_size(8 * sizeof(float))));

inline __attribute__((always_inline)) void SwapLaneBit(VecF& a, VecF& b, int bit) {
  static const VecI kLo[3] = {{0, 16, 2, 18, 4, 20, 6, 22, 8, 24, 10, 26, 12, 28, 14, 30},
                              {0, 1, 16, 17, 4, 5, 20, 21, 8, 9, 24, 25, 12, 13, 28, 29},
                              {0, 1, 2, 3, 16, 17, 18, 19, 8, 9, 10, 11, 24, 25, 26, 27}};
  static const VecI kHi[3] = {{1, 17, 3, 19, 5, 21, 7, 23, 9, 25, 11, 27, 13, 29, 15, 31},
                              {2, 3, 18, 19, 6, 7, 22, 23, 10, 11, 26, 27, 14, 15, 30, 31},
                              {4, 5, 6, 7, 20, 21, 22, 23, 12, 13, 14, 15, 28, 29, 30, 31}};
  const VecF lo = __builtin_shuffle(a, b, kLo[bit]), hi = __builtin_shuffle(a, b, kHi[bit]);
  a = lo;
  b = hi;
}

inline __attribute__((always_inline)) void TransposeHeadLanes(VecF (&m)[8], bool forward) {
  for (int s = 0; s < 3; ++s) {
    const int bit = forward ? s : 2 - s, step = 1 << bit;
    for (int x = 0; x < 8; ++x)
      if (!(x & step)) SwapLaneBit(m[x], m[x | step], bit);
  }
}

// 8 consecutive floats or bf16 values (raw bits) as floats, and stored back as either.
typedef uint16_t VecU16x8 __attribute__((vector_size(8 * sizeof(uint16_t))));
typedef uint32_t VecU32x8 __attribute__((vector_size(8 * sizeof(uint32_t))));
inline __attribute__((always_inline)) VecF8 LoadHalfVec(const float* p) {
  VecF8 x;
  __builtin_memcpy(&x, p, sizeof(x));
  return x;
}
inline __attribute__((always_inline)) VecF8 LoadHalfVec(const uint16_t* p) {
  VecU16x8 h;
  __builtin_memcpy(&h, p, sizeof(h));
  return WidenBf16<VecF8, VecU32x8>(h);
}
inline __attribute__((always_inline)) void StoreHalfVec(VecF8 x, float* p) { __builtin_memcpy(p, &x, sizeof(x)); }
inline __attribute__((always_inline)) void StoreHalfVec(VecF8 x, uint16_t* p) {
  const VecU16x8 h = NarrowToBf16<VecU32x8, VecU16x8>(x);
  __builtin_memcpy(p, &h, sizeof(h));
}

template <typename T>
inline __attribute__((always_inline)) void GatherHeadLanes(const T* src, int64_t stride, float (&dst)[8][kRayLanes],
                                                           float factor) {
  VecF m[8];
  for (int k = 0; k < 8; ++k)
    m[k] = __builtin_shufflevector(LoadHalfVec(src + k * stride), LoadHalfVec(src + (k + 8) * stride), 0, 1, 2, 3, 4,
                                   5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
  TransposeHeadLanes(m, /*forward=*/true);
  for (int c = 0; c < 8; ++c) {
    const VecF x = m[c] * factor;
    __builtin_memcpy(dst[c], &x, sizeof(x));
  }
}

template <typename T>
inline __attribute__((always_inline)) void ScatterHeadLanes(const float (&src)[8][kRayLanes], T* dst, int64_t stride) {
  VecF m[8];
  for (int c = 0; c < 8; ++c) m[c] = LoadVec(src[c]);
  TransposeHeadLanes(m, /*forward=*/false);
  for (int k = 0; k < 8; ++k) {
    StoreHalfVec(__builtin_shufflevector(m[k], m[k], 0, 1, 2, 3, 4, 5, 6, 7), dst + k * stride);
    StoreHalfVec(__builtin_shufflevector(m[k], m[k], 8, 9, 10, 11, 12, 13, 14, 15), dst + (k + 8) * stride);
  }
}

// Per key and lane the score's factor and offset (1, 0 or 0, -1e9 for a masked key; lanes past n keep
// every key) for rays [p0, p0 + n) of batch b: shared by the blocked forward and backward.
template <int64_t kD, typename T>
inline __attribute__((always_inline)) void KeyMaskLanes(const AttentionProblemOf<T>& pr, int64_t b, int64_t p0, int64_t n,
                                                        float (&keep)[kD][kRayLanes], float (&bias)[kD][kRayLanes]) {
  for (int64_t j = 0; j < kD; ++j) {
    const bool* m = pr.mask ? pr.mask + (b * kD + j) * pr.P + p0 : nullptr;
    for (int64_t r = 0; r < kRayLanes; ++r) {
      const bool kept = r >= n || !m || m[r];
      keep[j][r] = kept ? 1.0f : 0.0f;
      bias[j][r] = kept ? 0.0f : -1e9f;
    }
  }
}

// Rays [p0, p0 + n) of batch b, n <= kRayLanes; lanes past n compute on zeros and are not stored.
template <int64_t kD, int64_t kDh, typename T>
inline __attribute__((always_inline)) void AttentionRayBlock(const AttentionProblemOf<T>& pr, int64_t b, int64_t p0,
                                                             int64_t n) {
  static_assert(kDh == 8, "the lane transposes take 8 channels per head");
  const int64_t P = pr.P, C = pr.C, L = kRayLanes;
  // One head's tokens with the ray in the lane: [token][channel][ray]. Plain float arrays, written by
  // scalar stores and read as vectors (inserting lanes into vector variables one at a time compiles to
  // a store-and-reload per element: 4x slower).
  alignas(64) float q[kD][kDh][kRayLanes], k[kD][kDh][kRayLanes], v[kD][kDh][kRayLanes];
  alignas(64) float keep[kD][kRayLanes], bias[kD][kRayLanes];  // score * keep + bias: 1, 0 or 0, -1e9 (masked key)
  alignas(64) float o[kDh][kRayLanes];
  KeyMaskLanes<kD>(pr, b, p0, n, keep, bias);
  if (n < L) {  // zeros in the unused lanes
    for (auto* a : {&q, &k, &v}) std::fill(&(*a)[0][0][0], &(*a)[0][0][0] + kD * kDh * L, 0.0f);
  }
  for (int64_t h = 0; h < pr.heads; ++h) {
    const int64_t c0 = h * kDh;
    auto gather = [&](const T* base, float (&dst)[kD][kDh][kRayLanes], float factor) {
      for (int64_t i = 0; i < kD; ++i) {
        const T* src = base + ((b * kD + i) * P + p0) * C + c0;
        if (n == L) {
          GatherHeadLanes(src, C, dst[i], factor);
          continue;
        }
        for (int64_t r = 0; r < n; ++r)
          for (int64_t c = 0; c < kDh; ++c) dst[i][c][r] = cpu_math::AsFloat(src[r * C + c]) * factor;
      }
    };
    gather(pr.q, q, pr.scale);
    gather(pr.k, k, 1.0f);
    gather(pr.v, v, 1.0f);
    for (int64_t i = 0; i < kD; ++i) {
      VecF qi[kDh];
      for (int64_t c = 0; c < kDh; ++c) qi[c] = LoadVec(q[i][c]);
      VecF s[kD];
      for (int64_t j = 0; j < kD; ++j) {
        VecF acc = qi[0] * LoadVec(k[j][0]);
        for (int64_t c = 1; c < kDh; ++c) acc += qi[c] * LoadVec(k[j][c]);
        s[j] = acc * LoadVec(keep[j]) + LoadVec(bias[j]);
      }
      VecF mx = s[0];
      for (int64_t j = 1; j < kD; ++j) mx = s[j] > mx ? s[j] : mx;
      VecF sum{};
      VecF acc[kDh] = {};
      for (int64_t j = 0; j < kD; ++j) {
        const VecF e = ExpNonPositive(s[j] - mx);
        sum += e;
        for (int64_t c = 0; c < kDh; ++c) acc[c] += e * LoadVec(v[j][c]);
      }
      const VecF inv = 1.0f / sum;
      for (int64_t c = 0; c < kDh; ++c) {
        const VecF oc = acc[c] * inv;
        __builtin_memcpy(o[c], &oc, sizeof(oc));
      }
      T* dst = pr.out + ((b * kD + i) * P + p0) * C + c0;
      if (n == L) {
        ScatterHeadLanes(o, dst, C);
        continue;
      }
      for (int64_t r = 0; r < n; ++r)
        for (int64_t c = 0; c < kDh; ++c) cpu_math::StoreAs(o[c][r], dst + r * C + c);
    }
  }
}

// Ray blocks [begin, end) of the B x ceil(P / kRayLanes) blocks.
template <int64_t kD, int64_t kDh, typename T>
RAYFUSION_CPU_CLONES void AttentionRayBlocks(const AttentionProblemOf<T>& pr, int64_t begin, int64_t end) {
  const int64_t blocks = (pr.P + kRayLanes - 1) / kRayLanes;
  for (int64_t block = begin; block < end; ++block) {
    const int64_t b = block / blocks, p0 = (block % blocks) * kRayLanes;
    AttentionRayBlock<kD, kDh>(pr, b, p0, std::min(kRayLanes, pr.P - p0));
  }
}

// The blocked kernel for this shape, or null.
template <typename T>
using AttentionBlockFn = void (*)(const AttentionProblemOf<T>&, int64_t, int64_t);
template <typename T>
AttentionBlockFn<T> BlockedAttentionFor(const AttentionProblemOf<T>& pr) {
  if (pr.Dq != pr.Dk || pr.C != 8 * pr.heads) return nullptr;
  if (pr.Dk == 16) return &AttentionRayBlocks<16, 8, T>;
  if (pr.Dk == 8) return &AttentionRayBlocks<8, 8, T>;
  if (pr.Dk == 32) return &AttentionRayBlocks<32, 8, T>;
  return nullptr;
}

// Backward of AttentionRayBlock (same shapes, rays in vector lanes): per query the weights are recomputed
// and dS = A (dA - rowsum(A dA)) formed in registers; dk and dv accumulate over the queries in the block's
// arrays. As AttentionRaysBackward, masked keys pass no score gradient.
template <int64_t kD, int64_t kDh>
inline __attribute__((always_inline)) void AttentionRayBlockBackward(const AttentionGradProblem& g, int64_t b,
                                                                     int64_t p0, int64_t n) {
  static_assert(kDh == 8, "the lane transposes take 8 channels per head");
  const AttentionProblem& pr = g.fwd;
  const int64_t P = pr.P, C = pr.C, L = kRayLanes;
  alignas(64) float q[kD][kDh][kRayLanes], k[kD][kDh][kRayLanes], v[kD][kDh][kRayLanes], go[kD][kDh][kRayLanes];
  alignas(64) float dk[kD][kDh][kRayLanes], dv[kD][kDh][kRayLanes];
  alignas(64) float keep[kD][kRayLanes], bias[kD][kRayLanes];
  alignas(64) float dq[kDh][kRayLanes];
  KeyMaskLanes<kD>(pr, b, p0, n, keep, bias);
  if (n < L) {  // zeros in the unused lanes
    for (auto* a : {&q, &k, &v, &go}) std::fill(&(*a)[0][0][0], &(*a)[0][0][0] + kD * kDh * L, 0.0f);
  }
  for (int64_t h = 0; h < pr.heads; ++h) {
    const int64_t c0 = h * kDh;
    auto gather = [&](const float* base, float (&dst)[kD][kDh][kRayLanes], float factor) {
      for (int64_t i = 0; i < kD; ++i) {
        const float* src = base + ((b * kD + i) * P + p0) * C + c0;
        if (n == L) {
          GatherHeadLanes(src, C, dst[i], factor);
          continue;
        }
        for (int64_t r = 0; r < n; ++r)
          for (int64_t c = 0; c < kDh; ++c) dst[i][c][r] = src[r * C + c] * factor;
      }
    };
    auto scatter = [&](float* base, const float (&src)[kDh][kRayLanes], int64_t i) {
      float* dst = base + ((b * kD + i) * P + p0) * C + c0;
      if (n == L) return ScatterHeadLanes(src, dst, C);
      for (int64_t r = 0; r < n; ++r)
        for (int64_t c = 0; c < kDh; ++c) dst[r * C + c] = src[c][r];
    };
    gather(pr.q, q, pr.scale);
    gather(pr.k, k, 1.0f);
    gather(pr.v, v, 1.0f);
    gather(pr.out, go, 1.0f);  // the output gradient
    std::fill(&dk[0][0][0], &dk[0][0][0] + kD * kDh * L, 0.0f);
    std::fill(&dv[0][0][0], &dv[0][0][0] + kD * kDh * L, 0.0f);
    for (int64_t i = 0; i < kD; ++i) {
      VecF qi[kDh], gi[kDh];
      for (int64_t c = 0; c < kDh; ++c) qi[c] = LoadVec(q[i][c]), gi[c] = LoadVec(go[i][c]);
      VecF a[kD], da[kD];
      for (int64_t j = 0; j < kD; ++j) {
        VecF acc = qi[0] * LoadVec(k[j][0]), dacc = gi[0] * LoadVec(v[j][0]);
        for (int64_t c = 1; c < kDh; ++c) acc += qi[c] * LoadVec(k[j][c]), dacc += gi[c] * LoadVec(v[j][c]);
        a[j] = acc * LoadVec(keep[j]) + LoadVec(bias[j]);
        da[j] = dacc;
      }
      VecF mx = a[0];
      for (int64_t j = 1; j < kD; ++j) mx = a[j] > mx ? a[j] : mx;
      VecF sum{};
      for (int64_t j = 0; j < kD; ++j) a[j] = ExpNonPositive(a[j] - mx), sum += a[j];
      const VecF inv = 1.0f / sum;
      VecF delta{};
      for (int64_t j = 0; j < kD; ++j) a[j] *= inv, delta += a[j] * da[j];
      VecF dqi[kDh] = {};
      for (int64_t j = 0; j < kD; ++j) {
        const VecF ds = a[j] * (da[j] - delta) * LoadVec(keep[j]);  // of the score of scaled q and k
        for (int64_t c = 0; c < kDh; ++c) {
          dqi[c] += ds * LoadVec(k[j][c]);
          VecF dkc = LoadVec(dk[j][c]) + ds * qi[c], dvc = LoadVec(dv[j][c]) + a[j] * gi[c];
          __builtin_memcpy(dk[j][c], &dkc, sizeof(dkc));
          __builtin_memcpy(dv[j][c], &dvc, sizeof(dvc));
        }
      }
      for (int64_t c = 0; c < kDh; ++c) {
        const VecF d = dqi[c] * pr.scale;
        __builtin_memcpy(dq[c], &d, sizeof(d));
      }
      scatter(g.dq, dq, i);
    }
    for (int64_t j = 0; j < kD; ++j) {
      scatter(g.dk, dk[j], j);
      scatter(g.dv, dv[j], j);
    }
  }
}

template <int64_t kD, int64_t kDh>
RAYFUSION_CPU_CLONES void AttentionRayBlocksBackward(const AttentionGradProblem& g, int64_t begin, int64_t end) {
  const int64_t blocks = (g.fwd.P + kRayLanes - 1) / kRayLanes;
  for (int64_t block = begin; block < end; ++block) {
    const int64_t b = block / blocks, p0 = (block % blocks) * kRayLanes;
    AttentionRayBlockBackward<kD, kDh>(g, b, p0, std::min(kRayLanes, g.fwd.P - p0));
  }
}

using AttentionBlockBackwardFn = void (*)(const AttentionGradProblem&, int64_t, int64_t);
AttentionBlockBackwardFn BlockedAttentionBackwardFor(const AttentionProblem& pr) {
  if (pr.Dq != pr.Dk || pr.C != 8 * pr.heads) return nullptr;
  if (pr.Dk == 16) return &AttentionRayBlocksBackward<16, 8>;
  if (pr.Dk == 8) return &AttentionRayBlocksBackward<8, 8>;
  if (pr.Dk == 32) return &AttentionRayBlocksBackward<32, 8>;
  return nullptr;
}

// T: float, or uint16_t for a bf16 volume and output (raw bits).
template <typename T>
struct SamplingProblem {
  const T* volume;      // B x D x h x w x C
  const float* coords;  // voxels x 3
  const bool* valid;    // voxels
  T* out;               // voxels x C, written whole (zeros where nothing is sampled)
  int64_t D, h, w, C, per_batch;
};

// f(voxel, weight) for each of the 8 corners of the trilinear tap at (x, y, z) (voxels of a D x h x w
// grid) that lies inside the grid with a non-zero weight: voxel = (z h + y) w + x, zeros padding. Shared
// by the sampling and its backward, so that both see the same corners and weights.
template <typename F>
inline __attribute__((always_inline)) void ForEachTrilinearCorner(float x, float y, float z, int64_t D, int64_t h,
                                                                  int64_t w, F&& f) {
  const float fx = __builtin_floorf(x), fy = __builtin_floorf(y), fz = __builtin_floorf(z);
  const int64_t x0 = static_cast<int64_t>(fx), y0 = static_cast<int64_t>(fy), z0 = static_cast<int64_t>(fz);
  const float tx = x - fx, ty = y - fy, tz = z - fz;
  for (int corner = 0; corner < 8; ++corner) {
    const int64_t xi = x0 + (corner & 1), yi = y0 + ((corner >> 1) & 1), zi = z0 + ((corner >> 2) & 1);
    if (xi < 0 || xi >= w || yi < 0 || yi >= h || zi < 0 || zi >= D) continue;
    const float weight = ((corner & 1) ? tx : 1.0f - tx) * (((corner >> 1) & 1) ? ty : 1.0f - ty) *
                         (((corner >> 2) & 1) ? tz : 1.0f - tz);
    if (weight == 0.0f) continue;
    f((zi * h + yi) * w + xi, weight);
  }
}

// Output voxels [begin, end), each summed in acc (C floats) and written once: no separate zeroing pass
// over the output.
template <typename T>
RAYFUSION_CPU_CLONES void SampleVoxels(const SamplingProblem<T>& pr, int64_t begin, int64_t end, float* acc) {
  const int64_t D = pr.D, h = pr.h, w = pr.w, C = pr.C;
  for (int64_t n = begin; n < end; ++n) {
    std::fill(acc, acc + C, 0.0f);
    if (pr.valid[n]) {
      const T* volume = pr.volume + (n / pr.per_batch) * D * h * w * C;
      ForEachTrilinearCorner(pr.coords[3 * n], pr.coords[3 * n + 1], pr.coords[3 * n + 2], D, h, w,
                             [&](int64_t voxel, float weight) {
                               const T* src = volume + voxel * C;
                               for (int64_t c = 0; c < C; ++c) acc[c] += weight * cpu_math::AsFloat(src[c]);
                             });
    }
    T* o = pr.out + n * C;
    for (int64_t c = 0; c < C; ++c) cpu_math::StoreAs(acc[c], o + c);
  }
}

// Backward of SampleVoxels for output voxels [begin, end): each valid voxel's C gradients go to its 8
// corners with the forward's weights, into grad_volume (B x D x h x w x C; one buffer per thread, as
// neighbouring output voxels share corners).
struct SamplingGradProblem {
  const float* grad_out;  // voxels x C
  const float* coords;    // voxels x 3
  const bool* valid;      // voxels
  int64_t D, h, w, C, per_batch;
};

RAYFUSION_CPU_CLONES void SampleVoxelsBackward(const SamplingGradProblem& pr, float* grad_volume, int64_t begin,
                                               int64_t end) {
  const int64_t D = pr.D, h = pr.h, w = pr.w, C = pr.C;
  for (int64_t n = begin; n < end; ++n) {
    if (!pr.valid[n]) continue;
    const float* g = pr.grad_out + n * C;
    float* grad = grad_volume + (n / pr.per_batch) * D * h * w * C;
    ForEachTrilinearCorner(pr.coords[3 * n], pr.coords[3 * n + 1], pr.coords[3 * n + 2], D, h, w,
                           [&](int64_t voxel, float weight) {
                             float* dst = grad + voxel * C;
                             for (int64_t c = 0; c < C; ++c) dst[c] += weight * g[c];  // vectorises over channels
                           });
  }
}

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

bool UseCpuInferenceKernel(const torch::Tensor& q) {
  return q.device().is_cpu() && q.scalar_type() == torch::kFloat32 && !torch::GradMode::is_enabled() &&
         !torch::jit::tracer::isTracing();
}

bool UseCpuVolumeInferenceKernel(const torch::Tensor& t) {
  return t.device().is_cpu() && (t.scalar_type() == torch::kFloat32 || t.scalar_type() == torch::kBFloat16) &&
         !torch::GradMode::is_enabled() && !torch::jit::tracer::isTracing();
}

torch::Tensor RayAttentionCoreCpu(const torch::Tensor& q_in, const torch::Tensor& k_in, const torch::Tensor& v_in,
                                  const torch::Tensor& key_mask, int64_t heads, double scale) {
  RAYFUSION_CHECK(q_in.dim() == 4 && k_in.dim() == 4 && v_in.sizes() == k_in.sizes() && q_in.size(0) == k_in.size(0) &&
                      q_in.size(2) == k_in.size(2) && q_in.size(3) == k_in.size(3),
                  "ray attention kernel: expected q B x Dq x P x C and k, v B x Dk x P x C, got ", q_in.sizes(), ", ",
                  k_in.sizes(), ", ", v_in.sizes());
  // Named for OpProfile (op_profile.h), which counts its FLOPs from q and k.
  const std::vector<c10::IValue> profiled_inputs = {q_in, k_in};
  RECORD_FUNCTION("rayfusion::ray_attention_core", profiled_inputs);
  const int64_t B = q_in.size(0), Dq = q_in.size(1), P = q_in.size(2), C = q_in.size(3), Dk = k_in.size(1);
  RAYFUSION_CHECK(heads > 0 && C % heads == 0, "ray attention kernel: ", heads, " heads do not divide ", C, " channels");
  const torch::ScalarType type = q_in.scalar_type();
  RAYFUSION_CHECK((type == torch::kFloat32 || type == torch::kBFloat16) && k_in.scalar_type() == type &&
                      v_in.scalar_type() == type,
                  "ray attention kernel: q, k and v must all be float32 or all bf16, got ", q_in.scalar_type(), ", ",
                  k_in.scalar_type(), ", ", v_in.scalar_type());
  const torch::Tensor q = q_in.contiguous(), k = k_in.contiguous(), v = v_in.contiguous();
  torch::Tensor mask;
  if (key_mask.defined()) {
    RAYFUSION_CHECK(key_mask.dim() == 3 && key_mask.size(0) == B && key_mask.size(1) == Dk && key_mask.size(2) == P,
                    "ray attention kernel: key mask must be ", B, " x ", Dk, " x ", P, ", got ", key_mask.sizes());
    mask = key_mask.to(torch::kBool).contiguous();
  }
  RAYFUSION_CHECK(Dq <= kMaxAttentionTokens && Dk <= kMaxAttentionTokens && C / heads <= kMaxAttentionHeadChannels,
                  "ray attention kernel: at most ", kMaxAttentionTokens, " tokens and ", kMaxAttentionHeadChannels,
                  " channels per head, got ", Dq, ", ", Dk, " and ", C / heads);
  torch::Tensor out = torch::empty({B, Dq, P, C}, q.options());
  const bool* mp = mask.defined() ? mask.data_ptr<bool>() : nullptr;
  const float scale_f = static_cast<float>(scale);
  // Rays are independent: split them over the threads; ~50 rays is enough work per task.
  const int64_t blocks = B * ((P + kRayLanes - 1) / kRayLanes);
  if (type == torch::kBFloat16) {
    // bf16 tokens (bf16 inference, compute_precision.h): the blocked kernel reads and writes them as they
    // are, computing in float; other shapes run the float kernel on float copies.
    const AttentionProblemOf<uint16_t> problem{Bf16Bits(q), Bf16Bits(k), Bf16Bits(v), mp, Bf16Bits(out),
                                               Dq, Dk, P, C, heads, scale_f};
    if (const AttentionBlockFn<uint16_t> blocked = BlockedAttentionFor(problem)) {
      at::parallel_for(0, blocks, 4, [&](int64_t begin, int64_t end) { blocked(problem, begin, end); });
      return out;
    }
    return RayAttentionCoreCpu(q.to(torch::kFloat32), k.to(torch::kFloat32), v.to(torch::kFloat32), key_mask, heads,
                               scale)
        .to(torch::kBFloat16);
  }
  const AttentionProblem problem{q.data_ptr<float>(), k.data_ptr<float>(), v.data_ptr<float>(), mp,
                                 out.data_ptr<float>(), Dq, Dk, P, C, heads, scale_f};
  if (const AttentionBlockFn<float> blocked = BlockedAttentionFor(problem)) {
    at::parallel_for(0, blocks, 4, [&](int64_t begin, int64_t end) { blocked(problem, begin, end); });
  } else {
    at::parallel_for(0, B * P, 48, [&](int64_t begin, int64_t end) { AttentionRays(problem, begin, end); });
  }
  return out;
}

std::array<torch::Tensor, 3> RayAttentionCoreBackwardCpu(const torch::Tensor& q_in, const torch::Tensor& k_in,
                                                         const torch::Tensor& v_in, const torch::Tensor& key_mask,
                                                         const torch::Tensor& grad_out_in, int64_t heads, double scale) {
  RAYFUSION_CHECK(q_in.dim() == 4 && k_in.dim() == 4 && v_in.sizes() == k_in.sizes() && q_in.size(0) == k_in.size(0) &&
                      q_in.size(2) == k_in.size(2) && q_in.size(3) == k_in.size(3) &&
                      grad_out_in.sizes() == q_in.sizes(),
                  "ray attention backward kernel: expected q and the output gradient B x Dq x P x C and k, v B x Dk x "
                  "P x C, got ", q_in.sizes(), ", ", grad_out_in.sizes(), ", ", k_in.sizes(), ", ", v_in.sizes());
  const std::vector<c10::IValue> profiled_inputs = {q_in, k_in};
  RECORD_FUNCTION("rayfusion::ray_attention_core_backward", profiled_inputs);
  const int64_t B = q_in.size(0), Dq = q_in.size(1), P = q_in.size(2), C = q_in.size(3), Dk = k_in.size(1);
  RAYFUSION_CHECK(heads > 0 && C % heads == 0, "ray attention backward kernel: ", heads, " heads do not divide ", C,
                  " channels");
  RAYFUSION_CHECK(Dq <= kMaxAttentionTokens && Dk <= kMaxAttentionTokens && C / heads <= kMaxAttentionHeadChannels,
                  "ray attention backward kernel: at most ", kMaxAttentionTokens, " tokens and ",
                  kMaxAttentionHeadChannels, " channels per head, got ", Dq, ", ", Dk, " and ", C / heads);
  const torch::Tensor q = q_in.contiguous(), k = k_in.contiguous(), v = v_in.contiguous();
  const torch::Tensor grad_out = grad_out_in.to(torch::kFloat32).contiguous();
  torch::Tensor mask;
  if (key_mask.defined()) {
    RAYFUSION_CHECK(key_mask.dim() == 3 && key_mask.size(0) == B && key_mask.size(1) == Dk && key_mask.size(2) == P,
                    "ray attention backward kernel: key mask must be ", B, " x ", Dk, " x ", P, ", got ",
                    key_mask.sizes());
    mask = key_mask.to(torch::kBool).contiguous();
  }
  std::array<torch::Tensor, 3> grads = {torch::empty_like(q), torch::empty_like(k), torch::empty_like(v)};
  const AttentionGradProblem problem{
      {q.data_ptr<float>(), k.data_ptr<float>(), v.data_ptr<float>(), mask.defined() ? mask.data_ptr<bool>() : nullptr,
       const_cast<float*>(grad_out.data_ptr<float>()), Dq, Dk, P, C, heads, static_cast<float>(scale)},
      grads[0].data_ptr<float>(), grads[1].data_ptr<float>(), grads[2].data_ptr<float>()};
  if (const AttentionBlockBackwardFn blocked = BlockedAttentionBackwardFor(problem.fwd)) {
    const int64_t blocks = B * ((P + kRayLanes - 1) / kRayLanes);
    at::parallel_for(0, blocks, 4, [&](int64_t begin, int64_t end) { blocked(problem, begin, end); });
  } else {
    at::parallel_for(0, B * P, 32, [&](int64_t begin, int64_t end) { AttentionRaysBackward(problem, begin, end); });
  }
  return grads;
}

torch::Tensor SampleVolumeTrilinearCpu(const torch::Tensor& volume_in, const torch::Tensor& coords_in,
                                       const torch::Tensor& valid_in) {
  RAYFUSION_CHECK(volume_in.dim() == 5 && coords_in.dim() == 5 && coords_in.size(4) == 3 &&
                      coords_in.size(0) == volume_in.size(0) && valid_in.sizes() == coords_in.sizes().slice(0, 4),
                  "volume sampling kernel: expected volume B x C x D x h x w, coords B x D' x h' x w' x 3 and valid "
                  "B x D' x h' x w', got ", volume_in.sizes(), ", ", coords_in.sizes(), ", ", valid_in.sizes());
  const int64_t B = volume_in.size(0), C = volume_in.size(1), D = volume_in.size(2), h = volume_in.size(3),
                w = volume_in.size(4);
  const int64_t Do = coords_in.size(1), ho = coords_in.size(2), wo = coords_in.size(3);
  // B x D x h x w x C contiguous: the C channels of a voxel are adjacent. A bf16 volume (bf16 inference)
  // is read and sampled as it is, into a bf16 output; anything else as float.
  const bool bf16 = volume_in.scalar_type() == torch::kBFloat16;
  const torch::Tensor volume = (bf16 ? volume_in : volume_in.to(torch::kFloat32)).permute({0, 2, 3, 4, 1}).contiguous();
  const torch::Tensor coords = coords_in.to(torch::kFloat32).contiguous();
  const torch::Tensor valid = valid_in.to(torch::kBool).contiguous();
  torch::Tensor out = torch::empty({B, Do, ho, wo, C}, volume.options());
  const float* cp = coords.data_ptr<float>();
  const bool* mp = valid.data_ptr<bool>();
  const int64_t voxels = B * Do * ho * wo, per_batch = Do * ho * wo;
  auto sample = [&](const auto& problem) {
    at::parallel_for(0, voxels, 256, [&](int64_t begin, int64_t end) {
      std::vector<float> acc(static_cast<size_t>(C));
      SampleVoxels(problem, begin, end, acc.data());
    });
  };
  if (bf16) {
    sample(SamplingProblem<uint16_t>{Bf16Bits(volume), cp, mp, Bf16Bits(out), D, h, w, C, per_batch});
  } else {
    sample(SamplingProblem<float>{volume.data_ptr<float>(), cp, mp, out.data_ptr<float>(), D, h, w, C, per_batch});
  }
  return out.permute({0, 4, 1, 2, 3});
}

torch::Tensor SampleVolumeTrilinearBackwardCpu(const torch::Tensor& grad_out_in, const torch::Tensor& coords_in,
                                               const torch::Tensor& valid_in, at::IntArrayRef volume_sizes) {
  RAYFUSION_CHECK(volume_sizes.size() == 5 && coords_in.dim() == 5 && coords_in.size(4) == 3 &&
                      coords_in.size(0) == volume_sizes[0] && valid_in.sizes() == coords_in.sizes().slice(0, 4) &&
                      grad_out_in.dim() == 5 && grad_out_in.size(0) == volume_sizes[0] &&
                      grad_out_in.size(1) == volume_sizes[1] &&
                      grad_out_in.sizes().slice(2) == coords_in.sizes().slice(1, 3),
                  "volume sampling backward kernel: expected the output gradient B x C x D' x h' x w', coords B x D' "
                  "x h' x w' x 3 and valid B x D' x h' x w' for a volume ", volume_sizes, ", got ", grad_out_in.sizes(),
                  ", ", coords_in.sizes(), ", ", valid_in.sizes());
  const std::vector<c10::IValue> profiled_inputs = {grad_out_in};
  RECORD_FUNCTION("rayfusion::sample_volume_trilinear_backward", profiled_inputs);
  const int64_t B = volume_sizes[0], C = volume_sizes[1], D = volume_sizes[2], h = volume_sizes[3], w = volume_sizes[4];
  const int64_t Do = coords_in.size(1), ho = coords_in.size(2), wo = coords_in.size(3);
  const torch::Tensor grad_out = grad_out_in.to(torch::kFloat32).permute({0, 2, 3, 4, 1}).contiguous();  // voxels x C
  const torch::Tensor coords = coords_in.to(torch::kFloat32).contiguous();
  const torch::Tensor valid = valid_in.to(torch::kBool).contiguous();
  const int threads = std::max(1, at::get_num_threads());
  const int64_t volume_numel = B * D * h * w * C;
  torch::Tensor per_thread = torch::zeros({threads, volume_numel}, grad_out.options());
  const SamplingGradProblem problem{grad_out.data_ptr<float>(), coords.data_ptr<float>(), valid.data_ptr<bool>(), D, h,
                                    w, C, Do * ho * wo};
  float* buffers = per_thread.data_ptr<float>();
  at::parallel_for(0, B * Do * ho * wo, 256, [&](int64_t begin, int64_t end) {
    const int tid = at::get_thread_num();
    RAYFUSION_CHECK(tid >= 0 && tid < threads, "volume sampling backward kernel: thread ", tid, " of ", threads);
    SampleVoxelsBackward(problem, buffers + tid * volume_numel, begin, end);
  });
  // B x D x h x w x C -> B x C x D x h x w with channels-last strides.
  return (threads == 1 ? per_thread[0] : per_thread.sum(0)).view({B, D, h, w, C}).permute({0, 4, 1, 2, 3});
}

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
