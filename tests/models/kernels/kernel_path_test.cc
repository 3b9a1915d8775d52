#include "models/kernels/kernel_path.h"

#include <gtest/gtest.h>

namespace rayfusion {
namespace kernels {
namespace {

// The forced path is scoped and nests; an op whose kernel does not fit runs the torch ops whatever is forced.
TEST(KernelPath, ForcedPathIsScopedAndNeverForcesAKernelThatDoesNotFit) {
  EXPECT_EQ(PathWhere(true), KernelPath::kVector);
  EXPECT_EQ(PathWhere(false), KernelPath::kTorchOps);
  {
    testing::ForceKernelPath scalar(KernelPath::kScalar);
    EXPECT_EQ(PathWhere(true), KernelPath::kScalar);
    EXPECT_EQ(PathWhere(false), KernelPath::kTorchOps);
    {
      testing::ForceKernelPath torch_ops(KernelPath::kTorchOps);
      EXPECT_EQ(PathWhere(true), KernelPath::kTorchOps);
    }
    EXPECT_EQ(PathWhere(true), KernelPath::kScalar);
  }
  EXPECT_EQ(PathWhere(true), KernelPath::kVector);
  EXPECT_STREQ(KernelPathName(KernelPath::kScalar), "scalar");
}

// The ops' conditions: inference kernels take CPU float32 (bf16 where allowed) without gradients; training
// kernels CPU float32 where system.cpu_training_kernels is on; a tensor on another device (CUDA in a CUDA
// build; the meta device here) never fits.
TEST(KernelPath, ConditionsFollowDeviceTypeGradientsAndTheTrainingSwitch) {
  const torch::Tensor f = torch::ones({2}), b = f.to(torch::kBFloat16), d = f.to(torch::kFloat64);
  const torch::Tensor meta = torch::empty({2}, torch::TensorOptions().device(torch::kMeta));
  EXPECT_FALSE(InferenceKernelFits(f));  // gradients on
  EXPECT_TRUE(TrainingKernelFits(f));
  EXPECT_TRUE(KernelFits(f));
  EXPECT_FALSE(TrainingKernelFits(b) || TrainingKernelFits(d) || TrainingKernelFits(meta));
  {
    CpuTrainingKernelsGuard off(false);
    EXPECT_FALSE(TrainingKernelFits(f));
    EXPECT_FALSE(KernelFits(f));
    EXPECT_FALSE(CpuTrainingKernelsEnabled());
  }
  EXPECT_TRUE(CpuTrainingKernelsEnabled());
  torch::NoGradGuard no_grad;
  EXPECT_TRUE(InferenceKernelFits(f));
  EXPECT_FALSE(InferenceKernelFits(b));
  EXPECT_TRUE(InferenceKernelFits(b, /*bf16=*/true));
  EXPECT_FALSE(InferenceKernelFits(d, /*bf16=*/true));
  EXPECT_FALSE(InferenceKernelFits(meta, /*bf16=*/true));
  EXPECT_TRUE(KernelFits(f));
  EXPECT_FALSE(KernelFits(meta));
}

// The inference-only forms (a folded batch norm, oneDNN's fused conv, the chunked feed-forward) follow the
// bf16-inclusive inference condition, and are off where the torch ops are forced (what the tracer runs).
TEST(KernelPath, InferenceOnlyFormsAreOffWithGradientsAndForcedTorchOps) {
  const torch::Tensor b = torch::ones({2}, torch::kBFloat16);
  EXPECT_FALSE(InferenceOnlyForm(b));
  torch::NoGradGuard no_grad;
  EXPECT_TRUE(InferenceOnlyForm(b));
  {
    testing::ForceKernelPath scalar(KernelPath::kScalar);
    EXPECT_TRUE(InferenceOnlyForm(b));
  }
  testing::ForceKernelPath torch_ops(KernelPath::kTorchOps);
  EXPECT_FALSE(InferenceOnlyForm(b));
}

}  // namespace
}  // namespace kernels
}  // namespace rayfusion
