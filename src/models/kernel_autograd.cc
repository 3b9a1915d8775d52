#include "models/kernel_autograd.h"

#include "core/error.h"
#include "models/cpu_kernels.h"
#include "models/full_resolution_kernels.h"

namespace rayfusion {

namespace {

using torch::autograd::AutogradContext;
using torch::autograd::tensor_list;

class CatUpsampledNearestFunction : public torch::autograd::Function<CatUpsampledNearestFunction> {
 public:
  static torch::Tensor forward(AutogradContext* ctx, const torch::Tensor& skip, const torch::Tensor& coarse) {
    ctx->saved_data["skip_channels"] = skip.size(1);
    ctx->saved_data["coarse_sizes"] = coarse.sizes().vec();
    return CatUpsampledNearestCpu(skip, coarse);
  }

  static tensor_list backward(AutogradContext* ctx, tensor_list grad_outputs) {
    auto [skip, coarse] = CatUpsampledNearestBackwardCpu(grad_outputs[0], ctx->saved_data["skip_channels"].toInt(),
                                                        ctx->saved_data["coarse_sizes"].toIntVector());
    return {skip, coarse};
  }
};

class BatchNormActivationFunction : public torch::autograd::Function<BatchNormActivationFunction> {
 public:
  static torch::Tensor forward(AutogradContext* ctx, const torch::Tensor& x, const torch::Tensor& weight,
                               const torch::Tensor& bias, double eps, int64_t activation, torch::Tensor* batch_mean,
                               torch::Tensor* batch_var) {
    BatchNormActivationResult r =
        BatchNormActivationCpu(x, weight, bias, eps, static_cast<NormActivation>(activation));
    // x and y are what ATen's BatchNorm + in-place activation keep too.
    ctx->save_for_backward({x, r.y, weight});
    ctx->saved_data["mean"] = r.mean;
    ctx->saved_data["invstd"] = r.invstd;
    ctx->saved_data["activation"] = activation;
    *batch_mean = r.mean;
    *batch_var = r.var;
    return r.y;
  }

  static tensor_list backward(AutogradContext* ctx, tensor_list grad_outputs) {
    const auto saved = ctx->get_saved_variables();
    auto [dx, dweight, dbias] = BatchNormActivationBackwardCpu(
        grad_outputs[0], saved[0], saved[1], ctx->saved_data["mean"].toTensor(), ctx->saved_data["invstd"].toTensor(),
        saved[2], static_cast<NormActivation>(ctx->saved_data["activation"].toInt()));
    return {dx, dweight, dbias, torch::Tensor(), torch::Tensor(), torch::Tensor(), torch::Tensor()};
  }
};

class NLSPNPropagateFunction : public torch::autograd::Function<NLSPNPropagateFunction> {
 public:
  static torch::Tensor forward(AutogradContext* ctx, const torch::Tensor& depth_m, const torch::Tensor& affinity,
                               const torch::Tensor& centre, const torch::Tensor& pos_x, const torch::Tensor& pos_y,
                               const torch::Tensor& sparse_depth_m, int64_t iterations) {
    const torch::Tensor sparse = sparse_depth_m.numel() ? sparse_depth_m : torch::Tensor();
    torch::Tensor iterates;
    torch::Tensor out = NLSPNPropagateCpu(depth_m, affinity, centre, pos_x, pos_y, sparse, iterations, &iterates);
    // The steps' inputs (iterations x B x H x W floats: ~3 MiB at 176 x 256) instead of autograd's
    // per-step graph of B x 8 x H x W grids, samples and products.
    ctx->saved_data["iterates"] = iterates;
    ctx->saved_data["sparse"] = sparse_depth_m;
    ctx->save_for_backward({affinity, centre, pos_x, pos_y});
    return out;
  }

  static tensor_list backward(AutogradContext* ctx, tensor_list grad_outputs) {
    const auto saved = ctx->get_saved_variables();
    torch::Tensor sparse = ctx->saved_data["sparse"].toTensor();
    if (!sparse.numel()) sparse = torch::Tensor();
    const NLSPNPropagationGrads g = NLSPNPropagateBackwardCpu(ctx->saved_data["iterates"].toTensor(), saved[0],
                                                              saved[1], saved[2], saved[3], sparse, grad_outputs[0]);
    return {g.depth, g.affinity, g.centre, g.pos_x, g.pos_y, torch::Tensor(), torch::Tensor()};
  }
};

class NLSPNAffinityFunction : public torch::autograd::Function<NLSPNAffinityFunction> {
 public:
  static tensor_list forward(AutogradContext* ctx, const torch::Tensor& guidance, const torch::Tensor& confidence,
                             const torch::Tensor& gamma) {
    const double g = gamma.item<double>();
    NLSPNAffinities a = NLSPNAffinitiesCpu(guidance, confidence, g);
    // The inputs only (24 + 1 maps): the backward recomputes each pixel's taps and tanh.
    ctx->save_for_backward({guidance, confidence, gamma});
    return {a.weights, a.pos_x, a.pos_y};
  }

  static tensor_list backward(AutogradContext* ctx, tensor_list grad_outputs) {
    const auto saved = ctx->get_saved_variables();
    const NLSPNAffinityGrads g = NLSPNAffinitiesBackwardCpu(saved[0], saved[1], saved[2].item<double>(),
                                                            grad_outputs[0], grad_outputs[1], grad_outputs[2]);
    return {g.guidance, g.confidence, torch::full_like(saved[2], g.gamma)};
  }
};

// Function::apply needs defined tensors: an empty one stands for "none".
torch::Tensor OrEmpty(const torch::Tensor& t, const torch::TensorOptions& options) {
  return t.defined() ? t : torch::empty({0}, options);
}

}  // namespace

bool UseCpuTrainingKernel(const torch::Tensor& t) { return kernels::TrainingKernelFits(t); }

bool UseCpuKernel(const torch::Tensor& t) { return kernels::KernelFits(t); }

torch::Tensor CatUpsampledNearestWithGrad(const torch::Tensor& skip, const torch::Tensor& coarse) {
  return CatUpsampledNearestFunction::apply(skip, coarse);
}

torch::Tensor BatchNormActivationWithGrad(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias,
                                          double eps, NormActivation activation, torch::Tensor* batch_mean,
                                          torch::Tensor* batch_var) {
  RAYFUSION_CHECK(batch_mean != nullptr && batch_var != nullptr, "BatchNorm with gradient: no place for the statistics");
  return BatchNormActivationFunction::apply(x, weight, bias, eps, static_cast<int64_t>(activation), batch_mean,
                                            batch_var);
}

NLSPNAffinities NLSPNAffinitiesWithGrad(const torch::Tensor& guidance, const torch::Tensor& confidence,
                                        const torch::Tensor& gamma) {
  const tensor_list out = NLSPNAffinityFunction::apply(guidance, confidence, gamma);
  return {out[0], out[1], out[2]};
}

torch::Tensor NLSPNPropagateWithGrad(const torch::Tensor& depth_m, const torch::Tensor& affinity,
                                     const torch::Tensor& centre, const torch::Tensor& pos_x,
                                     const torch::Tensor& pos_y, const torch::Tensor& sparse_depth_m,
                                     int64_t iterations) {
  return NLSPNPropagateFunction::apply(depth_m, affinity, centre, pos_x, pos_y,
                                       OrEmpty(sparse_depth_m, depth_m.options()), iterations);
}

}  // namespace rayfusion
