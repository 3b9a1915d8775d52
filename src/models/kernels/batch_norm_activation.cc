#include "models/kernels/batch_norm_activation.h"

#include <ATen/Parallel.h>

#include <algorithm>
#include <cmath>
#include <vector>

#include "core/error.h"
#include "models/batch_norm.h"
#include "models/kernels/kernel_path.h"
#include "models/kernels/tensor_access.h"
#include "models/kernels/vec.h"

namespace rayfusion {
namespace kernels {

namespace {

// ---- Problem: a pixels x C row-major map (channels-last) per tensor, with per-channel vectors.

// The gradient through the activation (ELU alpha 1 or ReLU) for the output gradient g, read off the
// activation's output y: 1 where y > 0, else y + 1 (ELU) or 0 (ReLU).
template <bool kElu>
inline __attribute__((always_inline)) float ActivationGrad(float g, float y) {
  return y > 0.0f ? g : (kElu ? g * (y + 1.0f) : 0.0f);
}

// ---- Scalar loop.

// Per-channel sums over pixels [begin, end): of (x - shift) and its square (forward), or of g' and
// g' * (x - shift) with g' = grad_y times the activation's derivative read off y (backward). Float partial
// sums per block of kSumBlock pixels, added in double, so that a million pixels do not lose digits.
constexpr int64_t kSumBlock = 256;

template <bool kBackward, bool kElu>
inline __attribute__((always_inline)) void ChannelSumsLoop(const float* x, const float* grad_y, const float* y,
                                                           const float* shift, int64_t C, int64_t begin, int64_t end,
                                                           double* sum_a, double* sum_b) {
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
inline __attribute__((always_inline)) void NormActivateRowsLoop(const float* x, const float* scale, const float* offset,
                                                                int64_t C, int64_t begin, int64_t end, float* y) {
  for (int64_t p = begin; p < end; ++p) {
    const float* xp = x + p * C;
    float* yp = y + p * C;
    for (int64_t c = 0; c < C; ++c) {
      const float z = xp[c] * scale[c] + offset[c];
      yp[c] = kElu ? math::Elu(z) : (z > 0.0f ? z : 0.0f);
    }
  }
}

// grad_x = (g' - mean(g') - (x - mean) * k) * gain per channel, g' as in ChannelSumsLoop, over [begin, end).
template <bool kElu>
inline __attribute__((always_inline)) void NormActivateBackwardRowsLoop(const float* x, const float* grad_y,
                                                                        const float* y, const float* mean,
                                                                        const float* mean_g, const float* k,
                                                                        const float* gain, int64_t C, int64_t begin,
                                                                        int64_t end, float* grad_x) {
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

// The loops compiled without the vectoriser.
template <bool kBackward, bool kElu>
RAYFUSION_SCALAR_LOOP void ChannelSumsScalar(const float* x, const float* grad_y, const float* y, const float* shift,
                                             int64_t C, int64_t begin, int64_t end, double* sum_a, double* sum_b) {
  ChannelSumsLoop<kBackward, kElu>(x, grad_y, y, shift, C, begin, end, sum_a, sum_b);
}
template <bool kElu>
RAYFUSION_SCALAR_LOOP void NormActivateRowsScalar(const float* x, const float* scale, const float* offset, int64_t C,
                                                  int64_t begin, int64_t end, float* y) {
  NormActivateRowsLoop<kElu>(x, scale, offset, C, begin, end, y);
}
template <bool kElu>
RAYFUSION_SCALAR_LOOP void NormActivateBackwardRowsScalar(const float* x, const float* grad_y, const float* y,
                                                          const float* mean, const float* mean_g, const float* k,
                                                          const float* gain, int64_t C, int64_t begin, int64_t end,
                                                          float* grad_x) {
  NormActivateBackwardRowsLoop<kElu>(x, grad_y, y, mean, mean_g, k, gain, C, begin, end, grad_x);
}

// ---- Vector loop: the loops compiled per CPU target, GCC vectorising them over the channels.

template <bool kBackward, bool kElu>
RAYFUSION_CPU_CLONES void ChannelSums(const float* x, const float* grad_y, const float* y, const float* shift,
                                      int64_t C, int64_t begin, int64_t end, double* sum_a, double* sum_b) {
  ChannelSumsLoop<kBackward, kElu>(x, grad_y, y, shift, C, begin, end, sum_a, sum_b);
}
template <bool kElu>
RAYFUSION_CPU_CLONES void NormActivateRows(const float* x, const float* scale, const float* offset, int64_t C,
                                           int64_t begin, int64_t end, float* y) {
  NormActivateRowsLoop<kElu>(x, scale, offset, C, begin, end, y);
}
template <bool kElu>
RAYFUSION_CPU_CLONES void NormActivateBackwardRows(const float* x, const float* grad_y, const float* y,
                                                   const float* mean, const float* mean_g, const float* k,
                                                   const float* gain, int64_t C, int64_t begin, int64_t end,
                                                   float* grad_x) {
  NormActivateBackwardRowsLoop<kElu>(x, grad_y, y, mean, mean_g, k, gain, C, begin, end, grad_x);
}

// The loops of one path and activation.
struct BatchNormLoops {
  void (*forward_sums)(const float*, const float*, const float*, const float*, int64_t, int64_t, int64_t, double*,
                       double*);
  void (*backward_sums)(const float*, const float*, const float*, const float*, int64_t, int64_t, int64_t, double*,
                        double*);
  void (*activate)(const float*, const float*, const float*, int64_t, int64_t, int64_t, float*);
  void (*backward)(const float*, const float*, const float*, const float*, const float*, const float*, const float*,
                   int64_t, int64_t, int64_t, float*);
};
template <bool kElu>
BatchNormLoops LoopsOf(KernelPath path) {
  if (path == KernelPath::kVector)
    return {&ChannelSums<false, false>, &ChannelSums<true, kElu>, &NormActivateRows<kElu>,
            &NormActivateBackwardRows<kElu>};
  return {&ChannelSumsScalar<false, false>, &ChannelSumsScalar<true, kElu>, &NormActivateRowsScalar<kElu>,
          &NormActivateBackwardRowsScalar<kElu>};
}
BatchNormLoops LoopsFor(KernelPath path, NormActivation activation) {
  return activation == NormActivation::kElu ? LoopsOf<true>(path) : LoopsOf<false>(path);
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

// ---- Forward.

// The output (channels-last), the per-channel mean and 1 / sqrt(var + eps) (the backward's inputs) and
// the biased variance (the running statistics').
struct BatchNormActivationResult {
  torch::Tensor y, mean, invstd, var;
};
BatchNormActivationResult BatchNormActivationCpu(const torch::Tensor& x_in, const torch::Tensor& weight,
                                                 const torch::Tensor& bias, double eps, NormActivation activation,
                                                 KernelPath path) {
  RAYFUSION_CHECK(x_in.dim() == 4 && x_in.scalar_type() == torch::kFloat32 && weight.numel() == x_in.size(1) &&
                      bias.numel() == x_in.size(1) && x_in.numel() > x_in.size(1),
                  "BatchNorm kernel: expected a float N x C x H x W input with more than one value per channel "
                  "and C weights and biases, got ", x_in.sizes(), ", ", weight.sizes(), ", ", bias.sizes());
  RAYFUSION_RECORD_KERNEL("rayfusion::batch_norm_activation", x_in);
  const BatchNormLoops loops = LoopsFor(path, activation);
  const torch::Tensor x = ChannelsLastFloat(x_in);
  const int64_t C = x.size(1), pixels = x.numel() / C;
  const float* xp = x.data_ptr<float>();
  // Sums of x - x[first pixel]: a shift inside the data keeps E[d^2] - E[d]^2 from cancelling.
  const std::vector<float> shift(xp, xp + C);
  const torch::Tensor sums = ParallelChannelSums(pixels, C, [&](int64_t begin, int64_t end, double* sa, double* sb) {
    loops.forward_sums(xp, nullptr, nullptr, shift.data(), C, begin, end, sa, sb);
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
    loops.activate(xp, scale.data(), offset.data(), C, begin, end, yp);
  });
  return {y, mean, invstd, var};
}

// ---- Backward.

// Gradients of BatchNormActivationCpu's y for grad_y, from its input x and output y.
struct BatchNormActivationGrads {
  torch::Tensor x, weight, bias;
};
BatchNormActivationGrads BatchNormActivationBackwardCpu(const torch::Tensor& grad_y_in, const torch::Tensor& x_in,
                                                        const torch::Tensor& y_in, const torch::Tensor& mean_in,
                                                        const torch::Tensor& invstd_in, const torch::Tensor& weight,
                                                        NormActivation activation, KernelPath path) {
  RAYFUSION_CHECK(x_in.dim() == 4 && grad_y_in.sizes() == x_in.sizes() && y_in.sizes() == x_in.sizes() &&
                      mean_in.numel() == x_in.size(1) && invstd_in.numel() == x_in.size(1) &&
                      weight.numel() == x_in.size(1),
                  "BatchNorm backward kernel: gradient ", grad_y_in.sizes(), ", input ", x_in.sizes(), ", output ",
                  y_in.sizes(), " and ", mean_in.numel(), " channel statistics do not match");
  RAYFUSION_RECORD_KERNEL("rayfusion::batch_norm_activation_backward", grad_y_in);
  const BatchNormLoops loops = LoopsFor(path, activation);
  const torch::Tensor x = ChannelsLastFloat(x_in), y = ChannelsLastFloat(y_in), grad_y = ChannelsLastFloat(grad_y_in);
  const torch::Tensor mean = mean_in.to(torch::kFloat32).contiguous(), invstd = invstd_in.to(torch::kFloat32).contiguous();
  const torch::Tensor w = weight.to(torch::kFloat32).contiguous();
  const int64_t C = x.size(1), pixels = x.numel() / C;
  const float *xp = x.data_ptr<float>(), *yp = y.data_ptr<float>(), *gp = grad_y.data_ptr<float>();
  const float* mp = mean.data_ptr<float>();
  const torch::Tensor sums = ParallelChannelSums(pixels, C, [&](int64_t begin, int64_t end, double* sa, double* sb) {
    loops.backward_sums(xp, gp, yp, mp, C, begin, end, sa, sb);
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
    loops.backward(xp, gp, yp, mp, mean_g.data(), k.data(), gain.data(), C, begin, end, op);
  });
  return {grad_x, grad_weight, grad_bias};
}

using torch::autograd::AutogradContext;
using torch::autograd::tensor_list;

// The kernels with their gradient for x, weight and bias; the batch's mean and biased variance (for the
// running statistics) in *batch_mean and *batch_var.
class BatchNormActivationFunction : public torch::autograd::Function<BatchNormActivationFunction> {
 public:
  static torch::Tensor forward(AutogradContext* ctx, const torch::Tensor& x, const torch::Tensor& weight,
                               const torch::Tensor& bias, double eps, int64_t activation, int64_t path,
                               torch::Tensor* batch_mean, torch::Tensor* batch_var) {
    BatchNormActivationResult r = BatchNormActivationCpu(x, weight, bias, eps, static_cast<NormActivation>(activation),
                                                         static_cast<KernelPath>(path));
    // x and y are what ATen's BatchNorm + in-place activation keep too.
    ctx->save_for_backward({x, r.y, weight});
    ctx->saved_data["mean"] = r.mean;
    ctx->saved_data["invstd"] = r.invstd;
    ctx->saved_data["activation"] = activation;
    ctx->saved_data["path"] = path;
    *batch_mean = r.mean;
    *batch_var = r.var;
    return r.y;
  }

  static tensor_list backward(AutogradContext* ctx, tensor_list grad_outputs) {
    const auto saved = ctx->get_saved_variables();
    auto [dx, dweight, dbias] = BatchNormActivationBackwardCpu(
        grad_outputs[0], saved[0], saved[1], ctx->saved_data["mean"].toTensor(), ctx->saved_data["invstd"].toTensor(),
        saved[2], static_cast<NormActivation>(ctx->saved_data["activation"].toInt()),
        static_cast<KernelPath>(ctx->saved_data["path"].toInt()));
    return {dx, dweight, dbias, torch::Tensor(), torch::Tensor(), torch::Tensor(), torch::Tensor(), torch::Tensor()};
  }
};

// ---- Torch-op reference: the module's forward (batch or running statistics, the reducer's synchronous
// statistics where one is active), then the activation in place.
torch::Tensor BatchNormActivationTorchOps(const torch::Tensor& x, SyncBatchNorm2dImpl& bn, NormActivation activation) {
  torch::Tensor y = bn.forward(x);
  return activation == NormActivation::kElu ? torch::elu_(y) : y.relu_();
}

}  // namespace

// ---- The op.

torch::Tensor BatchNormActivation(const torch::Tensor& x, SyncBatchNorm2dImpl& bn, NormActivation activation) {
  const bool fits = bn.is_training() && !ActiveBatchNormReducer() && torch::GradMode::is_enabled() &&
                    TrainingKernelFits(x) && bn.momentum >= 0 && x.dim() == 4 &&
                    x.is_contiguous(at::MemoryFormat::ChannelsLast) && x.numel() > x.size(1);
  const KernelPath path = PathWhere(fits);
  if (path == KernelPath::kTorchOps) return BatchNormActivationTorchOps(x, bn, activation);
  torch::Tensor mean, var;
  const torch::Tensor y = BatchNormActivationFunction::apply(x, bn.weight, bn.bias, bn.eps,
                                                             static_cast<int64_t>(activation),
                                                             static_cast<int64_t>(path), &mean, &var);
  UpdateRunningStatistics(bn.running_mean, bn.running_var, bn.num_batches_tracked, bn.momentum, mean, var,
                          static_cast<double>(x.numel() / x.size(1)));
  return y;
}

}  // namespace kernels
}  // namespace rayfusion
