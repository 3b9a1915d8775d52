// How every CPU kernel op (kernels/*.h) chooses what runs, in one place. Each op holds the single choice
// between its vector kernel, its scalar kernel and the torch-op reference, and wraps a kernel in an
// autograd function where training needs its gradient; the modules call the op and nothing else.
//  - The torch ops wherever a kernel does not fit: another device (CUDA), the tracer (TorchScript export
//    records the torch ops), a dtype or shape the kernel does not take, gradients on where the op has no
//    hand-written backward or system.cpu_training_kernels is off.
//  - Otherwise the vector kernel; tests force the scalar kernel or the torch ops (testing::ForceKernelPath)
//    to compare all three.
#pragma once

#include <torch/torch.h>

#include "core/non_copyable.h"
#include "core/scoped_setting.h"

namespace rayfusion {
namespace kernels {

enum class KernelPath {
  kVector,    // the default: the hand-vectorised loop where the shape and the CPU allow, else the scalar loop
              // compiled per CPU target (vec.h)
  kScalar,    // the portable scalar loop (what a CPU without AVX-512, or a shape the vector loop does not take,
              // runs; a loop GCC vectorises by itself compiled without the vectoriser)
  kTorchOps,  // the reference: LibTorch's ops, differentiable by autograd, traceable
};
const char* KernelPathName(KernelPath path);

// system.cpu_training_kernels, process-wide (BuildModel applies it; default on): whether training runs the
// kernels with hand-written gradients.
void SetCpuTrainingKernelsEnabled(bool enabled);
bool CpuTrainingKernelsEnabled();

// Sets system.cpu_training_kernels for a scope, restoring it on exit.
using CpuTrainingKernelsGuard = ScopedSetting<bool, &CpuTrainingKernelsEnabled, &SetCpuTrainingKernelsEnabled>;

// The conditions the ops build their choice from (for kernels/*.cc; modules call the ops).
// An inference kernel fits t: CPU, float32 (or bf16 where `bf16` is true), gradients off, not traced.
bool InferenceKernelFits(const torch::Tensor& t, bool bf16 = false);
// A kernel with a hand-written gradient fits t: system.cpu_training_kernels on, CPU, float32, not traced.
bool TrainingKernelFits(const torch::Tensor& t);
// For a step with a kernel both ways, or whose result carries no gradient (one kernel serves both):
// InferenceKernelFits without gradients, TrainingKernelFits with them.
bool KernelFits(const torch::Tensor& t);
// The path of an op whose kernel fits (`fits`): the forced path of a ForceKernelPath scope, else kVector;
// kTorchOps where it does not fit.
KernelPath PathWhere(bool fits);

// For the inference-only forms outside the kernel ops (a batch norm folded into its conv, oneDNN's fused
// conv + activation, the feed-forward a few planes at a time): a CPU float32 or bf16 tensor, gradients off,
// not traced, and the torch ops not forced. The tracer and training take the plain form.
bool InferenceOnlyForm(const torch::Tensor& t);

namespace testing {

// Forces `path` on every kernel op for the scope (process-wide; restores the previous one on exit). An op
// whose kernel does not fit still runs the torch ops.
class ForceKernelPath : NonCopyable {
 public:
  explicit ForceKernelPath(KernelPath path);
  ~ForceKernelPath();

 private:
  KernelPath previous_;
};

}  // namespace testing

}  // namespace kernels
}  // namespace rayfusion
