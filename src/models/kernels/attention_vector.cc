// The attention op's vector kernels (attention.h): the common shapes (Dq = Dk = D of 8, 16 or 32, C / heads
// = 8) run kRayLanes rays at a time with one ray per vector lane. Why: per ray the work is tiny (a 16 x 16
// x 8 product per head) and every reduction (scores over channels, max and sum over keys) runs across lanes
// for free, with no horizontal sums, and one query's scores and output stay in registers. A block reads
// each plane's kRayLanes x C floats as one contiguous run instead of D strided tokens per ray.
#include <algorithm>

#include "models/kernels/attention_kernels.h"

namespace rayfusion {
namespace kernels {
namespace attention {

namespace {

using vec::LoadHalfVec;
using vec::LoadVec;
using vec::StoreHalfVec;
using vec::VecF;
using vec::VecI;

// One head's 8 channels of 16 rays (row r at src + r * stride) into [channel][ray] lanes, times factor,
// and back: 16 half-vector loads, 8 concatenations and 24 two-vector shuffles instead of 128 scalar
// moves (the scalar transposes took about half of the blocked kernels' time). Each shuffle stage swaps
// one bit of the vector index with one bit of the lane index; with [ray k | ray k + 8] as vector k, the
// three stages leave channel c in vector c with ray r in lane r. The stages are involutions, so the
// scatter runs them in reverse order.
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
// every key) for rays [p0, p0 + n) of batch b: shared by the forward and the backward.
template <int64_t kD, typename T>
inline __attribute__((always_inline)) void KeyMaskLanes(const Problem<T>& pr, int64_t b, int64_t p0, int64_t n,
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

// One head's kD tokens of rays [p0, p0 + n) of batch b (channels c0 ..) into [token][channel][ray] lanes,
// times factor; lanes past n are left as they are (zeros).
template <int64_t kD, int64_t kDh, typename T>
inline __attribute__((always_inline)) void GatherTokens(const T* base, int64_t b, int64_t p0, int64_t n, int64_t c0,
                                                        int64_t P, int64_t C, float (&dst)[kD][kDh][kRayLanes],
                                                        float factor) {
  for (int64_t i = 0; i < kD; ++i) {
    const T* src = base + ((b * kD + i) * P + p0) * C + c0;
    if (n == kRayLanes) {
      GatherHeadLanes(src, C, dst[i], factor);
      continue;
    }
    for (int64_t r = 0; r < n; ++r)
      for (int64_t c = 0; c < kDh; ++c) dst[i][c][r] = math::AsFloat(src[r * C + c]) * factor;
  }
}

// Token i's kDh channels of rays [p0, p0 + n) back from [channel][ray] lanes.
template <int64_t kD, int64_t kDh, typename T>
inline __attribute__((always_inline)) void ScatterToken(const float (&src)[kDh][kRayLanes], T* base, int64_t b,
                                                        int64_t p0, int64_t n, int64_t c0, int64_t P, int64_t C,
                                                        int64_t i) {
  T* dst = base + ((b * kD + i) * P + p0) * C + c0;
  if (n == kRayLanes) return ScatterHeadLanes(src, dst, C);
  for (int64_t r = 0; r < n; ++r)
    for (int64_t c = 0; c < kDh; ++c) math::StoreAs(src[c][r], dst + r * C + c);
}

// Rays [p0, p0 + n) of batch b, n <= kRayLanes; lanes past n compute on zeros and are not stored.
template <int64_t kD, int64_t kDh, typename T>
inline __attribute__((always_inline)) void AttentionRayBlock(const Problem<T>& pr, int64_t b, int64_t p0, int64_t n) {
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
    GatherTokens<kD, kDh>(pr.q, b, p0, n, c0, P, C, q, pr.scale);
    GatherTokens<kD, kDh>(pr.k, b, p0, n, c0, P, C, k, 1.0f);
    GatherTokens<kD, kDh>(pr.v, b, p0, n, c0, P, C, v, 1.0f);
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
        const VecF e = vec::ExpNonPositive(s[j] - mx);
        sum += e;
        for (int64_t c = 0; c < kDh; ++c) acc[c] += e * LoadVec(v[j][c]);
      }
      const VecF inv = 1.0f / sum;
      for (int64_t c = 0; c < kDh; ++c) {
        const VecF oc = acc[c] * inv;
        __builtin_memcpy(o[c], &oc, sizeof(oc));
      }
      ScatterToken<kD, kDh>(o, pr.out, b, p0, n, c0, P, C, i);
    }
  }
}

template <int64_t kD, int64_t kDh, typename T>
RAYFUSION_CPU_CLONES void AttentionRayBlocks(const Problem<T>& pr, int64_t begin, int64_t end) {
  const int64_t blocks = (pr.P + kRayLanes - 1) / kRayLanes;
  for (int64_t block = begin; block < end; ++block) {
    const int64_t b = block / blocks, p0 = (block % blocks) * kRayLanes;
    AttentionRayBlock<kD, kDh>(pr, b, p0, std::min(kRayLanes, pr.P - p0));
  }
}

// One head's tokens of a block for the backward: [token][channel][ray] lanes.
template <int64_t kD, int64_t kDh>
struct BlockLanes {
  alignas(64) float q[kD][kDh][kRayLanes], k[kD][kDh][kRayLanes], v[kD][kDh][kRayLanes], go[kD][kDh][kRayLanes];
  alignas(64) float dk[kD][kDh][kRayLanes], dv[kD][kDh][kRayLanes];
  alignas(64) float keep[kD][kRayLanes], bias[kD][kRayLanes];
  alignas(64) float dq[kDh][kRayLanes];
};

// Query i of the block's head: its weights recomputed and dS = A (dA - rowsum(A dA)) formed in registers;
// dq into l.dq, dk and dv accumulated in l.dk, l.dv.
template <int64_t kD, int64_t kDh>
inline __attribute__((always_inline)) void QueryBackwardLanes(BlockLanes<kD, kDh>& l, int64_t i, float scale) {
  VecF qi[kDh], gi[kDh];
  for (int64_t c = 0; c < kDh; ++c) qi[c] = LoadVec(l.q[i][c]), gi[c] = LoadVec(l.go[i][c]);
  VecF a[kD], da[kD];
  for (int64_t j = 0; j < kD; ++j) {
    VecF acc = qi[0] * LoadVec(l.k[j][0]), dacc = gi[0] * LoadVec(l.v[j][0]);
    for (int64_t c = 1; c < kDh; ++c) acc += qi[c] * LoadVec(l.k[j][c]), dacc += gi[c] * LoadVec(l.v[j][c]);
    a[j] = acc * LoadVec(l.keep[j]) + LoadVec(l.bias[j]);
    da[j] = dacc;
  }
  VecF mx = a[0];
  for (int64_t j = 1; j < kD; ++j) mx = a[j] > mx ? a[j] : mx;
  VecF sum{};
  for (int64_t j = 0; j < kD; ++j) a[j] = vec::ExpNonPositive(a[j] - mx), sum += a[j];
  const VecF inv = 1.0f / sum;
  VecF delta{};
  for (int64_t j = 0; j < kD; ++j) a[j] *= inv, delta += a[j] * da[j];
  VecF dqi[kDh] = {};
  for (int64_t j = 0; j < kD; ++j) {
    const VecF ds = a[j] * (da[j] - delta) * LoadVec(l.keep[j]);  // of the score of scaled q and k
    for (int64_t c = 0; c < kDh; ++c) {
      dqi[c] += ds * LoadVec(l.k[j][c]);
      VecF dkc = LoadVec(l.dk[j][c]) + ds * qi[c], dvc = LoadVec(l.dv[j][c]) + a[j] * gi[c];
      __builtin_memcpy(l.dk[j][c], &dkc, sizeof(dkc));
      __builtin_memcpy(l.dv[j][c], &dvc, sizeof(dvc));
    }
  }
  for (int64_t c = 0; c < kDh; ++c) {
    const VecF d = dqi[c] * scale;
    __builtin_memcpy(l.dq[c], &d, sizeof(d));
  }
}

// Backward of AttentionRayBlock (same shapes, rays in vector lanes); as the scalar kernel, masked keys pass
// no score gradient.
template <int64_t kD, int64_t kDh>
inline __attribute__((always_inline)) void AttentionRayBlockBackward(const GradProblem& g, int64_t b, int64_t p0,
                                                                     int64_t n) {
  static_assert(kDh == 8, "the lane transposes take 8 channels per head");
  const Problem<float>& pr = g.fwd;
  const int64_t P = pr.P, C = pr.C, L = kRayLanes;
  BlockLanes<kD, kDh> l;
  KeyMaskLanes<kD>(pr, b, p0, n, l.keep, l.bias);
  if (n < L) {  // zeros in the unused lanes
    for (auto* a : {&l.q, &l.k, &l.v, &l.go}) std::fill(&(*a)[0][0][0], &(*a)[0][0][0] + kD * kDh * L, 0.0f);
  }
  for (int64_t h = 0; h < pr.heads; ++h) {
    const int64_t c0 = h * kDh;
    GatherTokens<kD, kDh>(pr.q, b, p0, n, c0, P, C, l.q, pr.scale);
    GatherTokens<kD, kDh>(pr.k, b, p0, n, c0, P, C, l.k, 1.0f);
    GatherTokens<kD, kDh>(pr.v, b, p0, n, c0, P, C, l.v, 1.0f);
    GatherTokens<kD, kDh>(static_cast<const float*>(pr.out), b, p0, n, c0, P, C, l.go, 1.0f);  // the output gradient
    std::fill(&l.dk[0][0][0], &l.dk[0][0][0] + kD * kDh * L, 0.0f);
    std::fill(&l.dv[0][0][0], &l.dv[0][0][0] + kD * kDh * L, 0.0f);
    for (int64_t i = 0; i < kD; ++i) {
      QueryBackwardLanes(l, i, pr.scale);
      ScatterToken<kD, kDh>(l.dq, g.dq, b, p0, n, c0, P, C, i);
    }
    for (int64_t j = 0; j < kD; ++j) {
      ScatterToken<kD, kDh>(l.dk[j], g.dk, b, p0, n, c0, P, C, j);
      ScatterToken<kD, kDh>(l.dv[j], g.dv, b, p0, n, c0, P, C, j);
    }
  }
}

template <int64_t kD, int64_t kDh>
RAYFUSION_CPU_CLONES void AttentionRayBlocksBackward(const GradProblem& g, int64_t begin, int64_t end) {
  const int64_t blocks = (g.fwd.P + kRayLanes - 1) / kRayLanes;
  for (int64_t block = begin; block < end; ++block) {
    const int64_t b = block / blocks, p0 = (block % blocks) * kRayLanes;
    AttentionRayBlockBackward<kD, kDh>(g, b, p0, std::min(kRayLanes, g.fwd.P - p0));
  }
}

template <typename T>
BlockFn<T> ForwardFor(const Problem<T>& pr) {
  if (pr.Dq != pr.Dk || pr.C != 8 * pr.heads) return nullptr;
  if (pr.Dk == 16) return &AttentionRayBlocks<16, 8, T>;
  if (pr.Dk == 8) return &AttentionRayBlocks<8, 8, T>;
  if (pr.Dk == 32) return &AttentionRayBlocks<32, 8, T>;
  return nullptr;
}

}  // namespace

BlockFn<float> VectorForwardFor(const Problem<float>& pr) { return ForwardFor(pr); }
BlockFn<uint16_t> VectorForwardFor(const Problem<uint16_t>& pr) { return ForwardFor(pr); }

BlockBackwardFn VectorBackwardFor(const Problem<float>& pr) {
  if (pr.Dq != pr.Dk || pr.C != 8 * pr.heads) return nullptr;
  if (pr.Dk == 16) return &AttentionRayBlocksBackward<16, 8>;
  if (pr.Dk == 8) return &AttentionRayBlocksBackward<8, 8>;
  if (pr.Dk == 32) return &AttentionRayBlocksBackward<32, 8>;
  return nullptr;
}

}  // namespace attention
}  // namespace kernels
}  // namespace rayfusion
