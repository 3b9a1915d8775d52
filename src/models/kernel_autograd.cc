#include "models/kernel_autograd.h"

#include "core/error.h"
#include "models/cpu_kernels.h"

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

}  // namespace rayfusion
