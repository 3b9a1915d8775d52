#include "models/kernels/attention.h"

#include <ATen/Parallel.h>

#include <algorithm>
#include <array>
#include <vector>

#include "core/error.h"
#include "models/kernels/attention_kernels.h"
#include "models/kernels/kernel_path.h"
#include "models/kernels/tensor_access.h"

namespace rayfusion {
namespace kernels {

namespace {

using attention::GradProblem;
using attention::kRayLanes;
using Problem = attention::Problem<float>;

// ---- Scalar loop: one ray at a time, any shape.

// The softmax of key-major scores st[j * Dq + i] over the keys j, for every query i at once (vectorised
// over the queries): st becomes exp(score - max) and inv_sum the reciprocal of each query's sum, so the
// weights are st[j * Dq + i] * inv_sum[i]. Shared by the forward and backward loops.
inline __attribute__((always_inline)) void ExpScoresKeyMajor(float* st, int64_t Dq, int64_t Dk, float* mx,
                                                             float* inv_sum) {
  for (int64_t i = 0; i < Dq; ++i) mx[i] = st[i];
  for (int64_t j = 1; j < Dk; ++j)
    for (int64_t i = 0; i < Dq; ++i) mx[i] = st[j * Dq + i] > mx[i] ? st[j * Dq + i] : mx[i];
  for (int64_t j = 0; j < Dk; ++j)
    for (int64_t i = 0; i < Dq; ++i) st[j * Dq + i] = math::ExpNonPositive(st[j * Dq + i] - mx[i]);
  for (int64_t i = 0; i < Dq; ++i) inv_sum[i] = 0.0f;
  for (int64_t j = 0; j < Dk; ++j)
    for (int64_t i = 0; i < Dq; ++i) inv_sum[i] += st[j * Dq + i];
  for (int64_t i = 0; i < Dq; ++i) inv_sum[i] = 1.0f / inv_sum[i];
}

// Rays [begin, end) of the flattened B x P rays.
inline __attribute__((always_inline)) void AttentionRaysLoop(const Problem& pr, int64_t begin, int64_t end) {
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

// One ray's tokens in contiguous local rows (as in AttentionRaysLoop: a ray's tokens lie 4 KiB-multiples
// apart), their gradients and the head's scratch, for the backward loop.
struct RayGradScratch {
  float qt[kMaxAttentionHeadChannels * kMaxAttentionTokens];  // one head's scaled queries, transposed: dh x Dq
  float gt[kMaxAttentionHeadChannels * kMaxAttentionTokens];  // one head's output gradients, transposed
  float at[kMaxAttentionTokens * kMaxAttentionTokens];        // weights A, key-major: Dk x Dq
  float dst[kMaxAttentionTokens * kMaxAttentionTokens];       // dA, then dS (times scale), key-major
  float mx[kMaxAttentionTokens], sum[kMaxAttentionTokens], delta[kMaxAttentionTokens];
  bool masked[kMaxAttentionTokens];
  float *ql, *kl, *vl, *gl, *dql, *dkl, *dvl;  // Dq, Dk, Dk, Dq, Dq, Dk, Dk rows of C
};

// The gradients of one head (channels c0 .. c0 + dh) of the ray in s's rows, accumulated into its
// gradient rows.
inline __attribute__((always_inline)) void HeadBackward(const Problem& pr, RayGradScratch& s, int64_t c0) {
  const int64_t Dq = pr.Dq, Dk = pr.Dk, C = pr.C, dh = C / pr.heads;
  float* const qt = s.qt;
  float* const gt = s.gt;
  float* const at = s.at;
  float* const dst = s.dst;
  for (int64_t i = 0; i < Dq; ++i)
    for (int64_t c = 0; c < dh; ++c) {
      qt[c * Dq + i] = s.ql[i * C + c0 + c] * pr.scale;
      gt[c * Dq + i] = s.gl[i * C + c0 + c];
    }
  // Scores and dA = dO v^T, key-major, vectorised over the queries.
  for (int64_t j = 0; j < Dk; ++j) {
    float* aj = at + j * Dq;
    float* dj = dst + j * Dq;
    for (int64_t i = 0; i < Dq; ++i) aj[i] = 0.0f, dj[i] = 0.0f;
    for (int64_t c = 0; c < dh; ++c) {
      const float kc = s.kl[j * C + c0 + c], vc = s.vl[j * C + c0 + c];
      const float* qc = qt + c * Dq;
      const float* gc = gt + c * Dq;
      for (int64_t i = 0; i < Dq; ++i) aj[i] += kc * qc[i], dj[i] += vc * gc[i];
    }
    if (s.masked[j])
      for (int64_t i = 0; i < Dq; ++i) aj[i] = -1e9f;
  }
  ExpScoresKeyMajor(at, Dq, Dk, s.mx, s.sum);
  for (int64_t i = 0; i < Dq; ++i) s.delta[i] = 0.0f;
  for (int64_t j = 0; j < Dk; ++j)
    for (int64_t i = 0; i < Dq; ++i) {
      at[j * Dq + i] *= s.sum[i];
      s.delta[i] += at[j * Dq + i] * dst[j * Dq + i];
    }
  for (int64_t j = 0; j < Dk; ++j) {
    const float keep = s.masked[j] ? 0.0f : pr.scale;
    for (int64_t i = 0; i < Dq; ++i) dst[j * Dq + i] = at[j * Dq + i] * (dst[j * Dq + i] - s.delta[i]) * keep;
  }
  // dv_j = sum_i A_ij dO_i, dk_j = sum_i dS_ij q_i, dq_i = sum_j dS_ij k_j (vectorised over channels).
  for (int64_t j = 0; j < Dk; ++j) {
    float* dvj = s.dvl + j * C + c0;
    float* dkj = s.dkl + j * C + c0;
    const float* kj = s.kl + j * C + c0;
    for (int64_t i = 0; i < Dq; ++i) {
      const float a = at[j * Dq + i], ds = dst[j * Dq + i];
      const float* gi = s.gl + i * C + c0;
      const float* qi = s.ql + i * C + c0;
      float* dqi = s.dql + i * C + c0;
      for (int64_t c = 0; c < dh; ++c) {
        dvj[c] += a * gi[c];
        dkj[c] += ds * qi[c];
        dqi[c] += ds * kj[c];
      }
    }
  }
}

// Gradients of AttentionRaysLoop's output for rays [begin, end) (attention_kernels.h's GradProblem),
// recomputing S and A per ray instead of keeping B x P x heads x Dq x Dk weights.
inline __attribute__((always_inline)) void AttentionRaysBackwardLoop(const GradProblem& g, int64_t begin,
                                                                     int64_t end) {
  const Problem& pr = g.fwd;
  const int64_t Dq = pr.Dq, Dk = pr.Dk, P = pr.P, C = pr.C;
  const int64_t token_stride = P * C;
  RayGradScratch s;
  std::vector<float> local(static_cast<size_t>((4 * Dq + 5 * Dk) * C));
  s.ql = local.data();
  s.kl = s.ql + Dq * C;
  s.vl = s.kl + Dk * C;
  s.gl = s.vl + Dk * C;
  s.dql = s.gl + Dq * C;
  s.dkl = s.dql + Dq * C;
  s.dvl = s.dkl + Dk * C;
  for (int64_t ray = begin; ray < end; ++ray) {
    const int64_t b = ray / P, p = ray % P;
    const int64_t q_off = (b * Dq * P + p) * C, k_off = (b * Dk * P + p) * C;
    for (int64_t i = 0; i < Dq; ++i) {
      std::copy(pr.q + q_off + i * token_stride, pr.q + q_off + i * token_stride + C, s.ql + i * C);
      std::copy(pr.out + q_off + i * token_stride, pr.out + q_off + i * token_stride + C, s.gl + i * C);
    }
    for (int64_t j = 0; j < Dk; ++j) {
      std::copy(pr.k + k_off + j * token_stride, pr.k + k_off + j * token_stride + C, s.kl + j * C);
      std::copy(pr.v + k_off + j * token_stride, pr.v + k_off + j * token_stride + C, s.vl + j * C);
      s.masked[j] = pr.mask && !pr.mask[b * Dk * P + j * P + p];
    }
    std::fill(s.dql, s.dql + (Dq + 2 * Dk) * C, 0.0f);
    for (int64_t h = 0; h < pr.heads; ++h) HeadBackward(pr, s, h * (C / pr.heads));
    for (int64_t i = 0; i < Dq; ++i) std::copy(s.dql + i * C, s.dql + (i + 1) * C, g.dq + q_off + i * token_stride);
    for (int64_t j = 0; j < Dk; ++j) {
      std::copy(s.dkl + j * C, s.dkl + (j + 1) * C, g.dk + k_off + j * token_stride);
      std::copy(s.dvl + j * C, s.dvl + (j + 1) * C, g.dv + k_off + j * token_stride);
    }
  }
}

// The loops as the vector path runs them for shapes the vector kernel does not take (compiled per CPU
// target, GCC vectorising the inner loops), and as the scalar path runs them (without the vectoriser).
RAYFUSION_CPU_CLONES void AttentionRays(const Problem& pr, int64_t begin, int64_t end) {
  AttentionRaysLoop(pr, begin, end);
}
RAYFUSION_SCALAR_LOOP void AttentionRaysScalar(const Problem& pr, int64_t begin, int64_t end) {
  AttentionRaysLoop(pr, begin, end);
}
RAYFUSION_CPU_CLONES void AttentionRaysBackward(const GradProblem& g, int64_t begin, int64_t end) {
  AttentionRaysBackwardLoop(g, begin, end);
}
RAYFUSION_SCALAR_LOOP void AttentionRaysBackwardScalar(const GradProblem& g, int64_t begin, int64_t end) {
  AttentionRaysBackwardLoop(g, begin, end);
}

// ---- Vector loop: attention_vector.cc.

// ---- Forward.

void CheckAttentionShapes(const char* what, const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v,
                          const torch::Tensor& key_mask, int64_t heads) {
  RAYFUSION_CHECK(q.dim() == 4 && k.dim() == 4 && v.sizes() == k.sizes() && q.size(0) == k.size(0) &&
                      q.size(2) == k.size(2) && q.size(3) == k.size(3),
                  what, ": expected q B x Dq x P x C and k, v B x Dk x P x C, got ", q.sizes(), ", ", k.sizes(), ", ",
                  v.sizes());
  const int64_t B = q.size(0), Dq = q.size(1), P = q.size(2), C = q.size(3), Dk = k.size(1);
  RAYFUSION_CHECK(heads > 0 && C % heads == 0, what, ": ", heads, " heads do not divide ", C, " channels");
  RAYFUSION_CHECK(Dq <= kMaxAttentionTokens && Dk <= kMaxAttentionTokens && C / heads <= kMaxAttentionHeadChannels,
                  what, ": at most ", kMaxAttentionTokens, " tokens and ", kMaxAttentionHeadChannels,
                  " channels per head, got ", Dq, ", ", Dk, " and ", C / heads);
  RAYFUSION_CHECK(!key_mask.defined() || (key_mask.dim() == 3 && key_mask.size(0) == B && key_mask.size(1) == Dk &&
                                          key_mask.size(2) == P),
                  what, ": key mask must be ", B, " x ", Dk, " x ", P, ", got ", key_mask.sizes());
}

// The forward kernel: float32 or bf16 q, k, v (any strides; made contiguous), `path` kVector or kScalar.
torch::Tensor RayAttentionCoreCpu(const torch::Tensor& q_in, const torch::Tensor& k_in, const torch::Tensor& v_in,
                                  const torch::Tensor& key_mask, int64_t heads, double scale, KernelPath path) {
  CheckAttentionShapes("ray attention kernel", q_in, k_in, v_in, key_mask, heads);
  // Named for OpProfile (op_profile.h), which counts its FLOPs from q and k.
  RAYFUSION_RECORD_KERNEL("rayfusion::ray_attention_core", q_in, k_in);
  const int64_t B = q_in.size(0), Dq = q_in.size(1), P = q_in.size(2), C = q_in.size(3), Dk = k_in.size(1);
  const torch::ScalarType type = q_in.scalar_type();
  RAYFUSION_CHECK((type == torch::kFloat32 || type == torch::kBFloat16) && k_in.scalar_type() == type &&
                      v_in.scalar_type() == type,
                  "ray attention kernel: q, k and v must all be float32 or all bf16, got ", q_in.scalar_type(), ", ",
                  k_in.scalar_type(), ", ", v_in.scalar_type());
  const torch::Tensor q = q_in.contiguous(), k = k_in.contiguous(), v = v_in.contiguous();
  const torch::Tensor mask = key_mask.defined() ? key_mask.to(torch::kBool).contiguous() : key_mask;
  torch::Tensor out = torch::empty({B, Dq, P, C}, q.options());
  const bool* mp = DataOrNull<bool>(mask);
  const float scale_f = static_cast<float>(scale);
  // Rays are independent: split them over the threads; ~50 rays is enough work per task.
  const int64_t blocks = B * ((P + kRayLanes - 1) / kRayLanes);
  const bool vector = path == KernelPath::kVector;
  if (type == torch::kBFloat16) {
    // bf16 tokens (bf16 inference, compute_precision.h): the vector kernel reads and writes them as they
    // are, computing in float; other shapes (and the scalar path) run the float kernel on float copies.
    const attention::Problem<uint16_t> problem{Bf16Bits(q), Bf16Bits(k), Bf16Bits(v), mp, Bf16Bits(out),
                                               Dq, Dk, P, C, heads, scale_f};
    if (const auto blocked = vector ? attention::VectorForwardFor(problem) : nullptr) {
      at::parallel_for(0, blocks, 4, [&](int64_t begin, int64_t end) { blocked(problem, begin, end); });
      return out;
    }
    return RayAttentionCoreCpu(q.to(torch::kFloat32), k.to(torch::kFloat32), v.to(torch::kFloat32), key_mask, heads,
                               scale, path)
        .to(torch::kBFloat16);
  }
  const Problem problem{q.data_ptr<float>(), k.data_ptr<float>(), v.data_ptr<float>(), mp,
                        out.data_ptr<float>(), Dq, Dk, P, C, heads, scale_f};
  if (const auto blocked = vector ? attention::VectorForwardFor(problem) : nullptr) {
    at::parallel_for(0, blocks, 4, [&](int64_t begin, int64_t end) { blocked(problem, begin, end); });
  } else {
    const auto rays = vector ? &AttentionRays : &AttentionRaysScalar;
    at::parallel_for(0, B * P, 48, [&](int64_t begin, int64_t end) { rays(problem, begin, end); });
  }
  return out;
}

// ---- Backward.

// Gradients {dq, dk, dv} of RayAttentionCoreCpu's float32 output for its gradient grad_out (B x Dq x P x C).
std::array<torch::Tensor, 3> RayAttentionCoreBackwardCpu(const torch::Tensor& q_in, const torch::Tensor& k_in,
                                                         const torch::Tensor& v_in, const torch::Tensor& key_mask,
                                                         const torch::Tensor& grad_out_in, int64_t heads, double scale,
                                                         KernelPath path) {
  CheckAttentionShapes("ray attention backward kernel", q_in, k_in, v_in, key_mask, heads);
  RAYFUSION_CHECK(grad_out_in.sizes() == q_in.sizes(), "ray attention backward kernel: the output gradient must be ",
                  q_in.sizes(), ", got ", grad_out_in.sizes());
  RAYFUSION_RECORD_KERNEL("rayfusion::ray_attention_core_backward", q_in, k_in);
  const int64_t B = q_in.size(0), Dq = q_in.size(1), P = q_in.size(2), C = q_in.size(3), Dk = k_in.size(1);
  const torch::Tensor q = q_in.contiguous(), k = k_in.contiguous(), v = v_in.contiguous();
  const torch::Tensor grad_out = grad_out_in.to(torch::kFloat32).contiguous();
  const torch::Tensor mask = key_mask.defined() ? key_mask.to(torch::kBool).contiguous() : key_mask;
  std::array<torch::Tensor, 3> grads = {torch::empty_like(q), torch::empty_like(k), torch::empty_like(v)};
  const GradProblem problem{{q.data_ptr<float>(), k.data_ptr<float>(), v.data_ptr<float>(), DataOrNull<bool>(mask),
                             const_cast<float*>(grad_out.data_ptr<float>()), Dq, Dk, P, C, heads,
                             static_cast<float>(scale)},
                            grads[0].data_ptr<float>(), grads[1].data_ptr<float>(), grads[2].data_ptr<float>()};
  const bool vector = path == KernelPath::kVector;
  if (const auto blocked = vector ? attention::VectorBackwardFor(problem.fwd) : nullptr) {
    const int64_t blocks = B * ((P + kRayLanes - 1) / kRayLanes);
    at::parallel_for(0, blocks, 4, [&](int64_t begin, int64_t end) { blocked(problem, begin, end); });
  } else {
    const auto rays = vector ? &AttentionRaysBackward : &AttentionRaysBackwardScalar;
    at::parallel_for(0, B * P, 32, [&](int64_t begin, int64_t end) { rays(problem, begin, end); });
  }
  return grads;
}

using torch::autograd::AutogradContext;
using torch::autograd::tensor_list;

// The kernels with their gradient for q, k and v (not twice differentiable).
class RayAttentionCoreFunction : public torch::autograd::Function<RayAttentionCoreFunction> {
 public:
  static torch::Tensor forward(AutogradContext* ctx, const torch::Tensor& q, const torch::Tensor& k,
                               const torch::Tensor& v, const torch::Tensor& key_mask, int64_t heads, double scale,
                               int64_t path) {
    ctx->save_for_backward({q, k, v});
    ctx->saved_data["key_mask"] = key_mask;  // an empty tensor = no mask (Function::apply needs defined tensors)
    ctx->saved_data["heads"] = heads;
    ctx->saved_data["scale"] = scale;
    ctx->saved_data["path"] = path;
    return RayAttentionCoreCpu(q, k, v, key_mask.numel() ? key_mask : torch::Tensor(), heads, scale,
                               static_cast<KernelPath>(path));
  }

  static tensor_list backward(AutogradContext* ctx, tensor_list grad_outputs) {
    const auto saved = ctx->get_saved_variables();
    torch::Tensor key_mask = ctx->saved_data["key_mask"].toTensor();
    if (!key_mask.numel()) key_mask = torch::Tensor();
    auto [dq, dk, dv] = RayAttentionCoreBackwardCpu(
        saved[0], saved[1], saved[2], key_mask, grad_outputs[0], ctx->saved_data["heads"].toInt(),
        ctx->saved_data["scale"].toDouble(), static_cast<KernelPath>(ctx->saved_data["path"].toInt()));
    return {dq, dk, dv, torch::Tensor(), torch::Tensor(), torch::Tensor(), torch::Tensor()};
  }
};

// ---- Torch-op reference.

// B x L x P x C -> B x P x heads x L x dh: one batch of tiny matrices per ray and head.
torch::Tensor RayAttentionCoreTorchOps(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v,
                                       const torch::Tensor& key_mask, int64_t heads, double scale, double dropout) {
  const int64_t B = q.size(0), Dq = q.size(1), P = q.size(2), C = q.size(3), Dk = k.size(1), dh = C / heads;
  auto split = [&](const torch::Tensor& x, int64_t L) { return x.view({B, L, P, heads, dh}).permute({0, 2, 3, 1, 4}); };
  torch::Tensor scores = torch::matmul(split(q, Dq), split(k, Dk).transpose(-2, -1)) * scale;  // B P heads Dq Dk
  if (key_mask.defined()) {
    scores = scores.masked_fill(key_mask.logical_not().permute({0, 2, 1}).view({B, P, 1, 1, Dk}), -1e9);
  }
  torch::Tensor attention = torch::softmax(scores, -1);
  if (dropout > 0.0) attention = torch::dropout(attention, dropout, true);
  return torch::matmul(attention, split(v, Dk))  // B P heads Dq dh
      .permute({0, 3, 1, 2, 4})
      .reshape({B, Dq, P, C});
}

}  // namespace

// ---- The op.

torch::Tensor RayAttentionCore(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v,
                               const torch::Tensor& key_mask, int64_t heads, double scale, double dropout) {
  const bool fits = dropout <= 0.0 && q.dim() == 4 && k.dim() == 4 && q.size(1) <= kMaxAttentionTokens &&
                    k.size(1) <= kMaxAttentionTokens && heads > 0 && q.size(3) / heads <= kMaxAttentionHeadChannels;
  const bool inference = fits && InferenceKernelFits(q, /*bf16=*/true);
  const bool training = fits && !inference && TrainingKernelFits(q);
  const KernelPath path = PathWhere(inference || training);
  if (path == KernelPath::kTorchOps) return RayAttentionCoreTorchOps(q, k, v, key_mask, heads, scale, dropout);
  if (inference) return RayAttentionCoreCpu(q, k, v, key_mask, heads, scale, path);
  const torch::Tensor mask = key_mask.defined() ? key_mask : torch::empty({0}, q.options().dtype(torch::kBool));
  return RayAttentionCoreFunction::apply(q, k, v, mask, heads, scale, static_cast<int64_t>(path));
}

}  // namespace kernels
}  // namespace rayfusion
