// The CPU kernels of cpu_kernels.h as autograd functions, so that training runs them too: forward = the
// inference kernel, backward = a hand-written kernel of the same kind. Why: LibTorch 1.13 runs the
// torch-op versions far below the machine's speed on CPU (the per-ray attention's tiny batched matmuls
// cost ~60 % of a training step at 176 x 256, most of it per-matrix dispatch). The functions are not
// twice differentiable, and TorchScript export keeps tracing the torch ops (UseCpuTrainingKernel is
// false under the tracer).
#pragma once

#include <torch/torch.h>

#include "models/kernels/kernel_path.h"

namespace rayfusion {

// True when the kernels with hand-written gradients may replace the torch ops for `t` while gradients
// are on: CPU float32, not being traced, and enabled (system.cpu_training_kernels).
bool UseCpuTrainingKernel(const torch::Tensor& t);

// For a step with a kernel both ways: the inference kernel's condition without gradients
// (UseCpuInferenceKernel), UseCpuTrainingKernel with them. Also for steps whose result carries no
// gradient (the support window's bounds, the sparse volume), whose one kernel serves both.
bool UseCpuKernel(const torch::Tensor& t);

// system.cpu_training_kernels (kernels/kernel_path.h).
using kernels::CpuTrainingKernelsEnabled;
using kernels::CpuTrainingKernelsGuard;
using kernels::SetCpuTrainingKernelsEnabled;

}  // namespace rayfusion
