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

}  // namespace

bool UseCpuTrainingKernel(const torch::Tensor& t) { return kernels::TrainingKernelFits(t); }

bool UseCpuKernel(const torch::Tensor& t) { return kernels::KernelFits(t); }

torch::Tensor CatUpsampledNearestWithGrad(const torch::Tensor& skip, const torch::Tensor& coarse) {
  return CatUpsampledNearestFunction::apply(skip, coarse);
}

}  // namespace rayfusion
