#include "models/kernels/kernel_path.h"

#include <torch/csrc/jit/frontend/tracer.h>

#include <atomic>

namespace rayfusion {
namespace kernels {

namespace {

std::atomic<bool> training_kernels_enabled{true};
std::atomic<KernelPath> forced_path{KernelPath::kVector};

}  // namespace

const char* KernelPathName(KernelPath path) {
  switch (path) {
    case KernelPath::kVector:
      return "vector";
    case KernelPath::kScalar:
      return "scalar";
    case KernelPath::kTorchOps:
      return "torch ops";
  }
  return "?";
}

void SetCpuTrainingKernelsEnabled(bool enabled) { training_kernels_enabled = enabled; }
bool CpuTrainingKernelsEnabled() { return training_kernels_enabled; }

bool InferenceKernelFits(const torch::Tensor& t, bool bf16) {
  return t.device().is_cpu() && (t.scalar_type() == torch::kFloat32 || (bf16 && t.scalar_type() == torch::kBFloat16)) &&
         !torch::GradMode::is_enabled() && !torch::jit::tracer::isTracing();
}

bool TrainingKernelFits(const torch::Tensor& t) {
  return training_kernels_enabled && t.device().is_cpu() && t.scalar_type() == torch::kFloat32 &&
         !torch::jit::tracer::isTracing();
}

bool KernelFits(const torch::Tensor& t) {
  return torch::GradMode::is_enabled() ? TrainingKernelFits(t) : InferenceKernelFits(t);
}

KernelPath PathWhere(bool fits) { return fits ? forced_path.load() : KernelPath::kTorchOps; }

bool InferenceOnlyForm(const torch::Tensor& t) {
  return InferenceKernelFits(t, /*bf16=*/true) && forced_path.load() != KernelPath::kTorchOps;
}

namespace testing {

ForceKernelPath::ForceKernelPath(KernelPath path) : previous_(forced_path.exchange(path)) {}
ForceKernelPath::~ForceKernelPath() { forced_path = previous_; }

}  // namespace testing

}  // namespace kernels
}  // namespace rayfusion
