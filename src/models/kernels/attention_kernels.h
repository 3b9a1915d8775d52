// Internal to the attention op (attention.cc, attention_vector.cc): the problem the kernels solve and the
// vector kernels' entry points.
#pragma once

#include <cstdint>

#include "models/kernels/attention.h"
#include "models/kernels/vec.h"

namespace rayfusion {
namespace kernels {
namespace attention {

// T: float, or uint16_t for bf16 (raw bits; only the vector forward kernel reads and writes bf16).
template <typename T>
struct Problem {
  const T* q;  // B x Dq x P x C
  const T* k;  // B x Dk x P x C
  const T* v;
  const bool* mask;  // B x Dk x P, null = no mask
  T* out;            // B x Dq x P x C
  int64_t Dq, Dk, P, C, heads;
  float scale;
};

// The backward's: with S = scale q k^T (masked keys -1e9), A = softmax_j(S) and O = A v, given dO:
// dv = A^T dO, dA = dO v^T, dS = A (dA - rowsum(A dA)), dq = scale dS k, dk = scale dS^T q; masked keys get
// no score gradient (their score is a constant, as masked_fill's).
struct GradProblem {
  Problem<float> fwd;  // fwd.out = dO (read)
  float* dq;
  float* dk;
  float* dv;
};

// Rays per vector pass: one per lane.
constexpr int64_t kRayLanes = vec::kLanes;

// The vector kernel for the problem's shape (Dq = Dk = 8, 16 or 32 tokens, 8 channels per head), or null:
// runs ray blocks [begin, end) of the B x ceil(P / kRayLanes) blocks.
template <typename T>
using BlockFn = void (*)(const Problem<T>&, int64_t, int64_t);
BlockFn<float> VectorForwardFor(const Problem<float>& pr);
BlockFn<uint16_t> VectorForwardFor(const Problem<uint16_t>& pr);
using BlockBackwardFn = void (*)(const GradProblem&, int64_t, int64_t);
BlockBackwardFn VectorBackwardFor(const Problem<float>& pr);

}  // namespace attention
}  // namespace kernels
}  // namespace rayfusion
