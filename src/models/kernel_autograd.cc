#include "models/kernel_autograd.h"

namespace rayfusion {

bool UseCpuTrainingKernel(const torch::Tensor& t) { return kernels::TrainingKernelFits(t); }

bool UseCpuKernel(const torch::Tensor& t) { return kernels::KernelFits(t); }

}  // namespace rayfusion
