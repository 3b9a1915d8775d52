// system.precision: the arithmetic type of the convolutions (and of the linears, which run as 1x1
// convolutions, TokenLinear). bf16 runs them through oneDNN's bf16 kernels, 3-5x faster than fp32 for the
// network's convolutions forward and backward on a CPU with AVX-512 BF16 (docs/history/speed-log.md). In
// training their inputs and outputs stay fp32 (cast at each call), so normalisation, softmax,
// the depth regression, NLSPN's propagation, the alignment, the attention core, the losses and the
// optimiser (and its fp32 weights) stay fp32. At inference (InferenceInBf16) the volumes stay bf16 from
// conv to conv instead: through the cost volume's U-Net, the whole fusion stage (its tokens; the attention
// core, the LayerNorms and the alignment read and write bf16 and compute in float) and into the depth
// regression, and the fused state carried to the next frame is bf16; the plane softmax, the depths, the
// confidence, NLSPN and the camera geometry stay float32. Process-wide, like system.threads; TorchScript
// export always traces fp32.
#pragma once

#include <torch/torch.h>

#include <string>

#include "core/non_copyable.h"
#include "core/scoped_setting.h"
#include "models/fused_conv.h"  // ConvActivation

namespace rayfusion {

enum class ComputePrecision { kFp32, kBf16 };

// "fp32" | "bf16" | "auto" (bf16 where the CPU has native bf16, SystemInfo::bf16 == "native", else fp32);
// anything else is a rayfusion::Error naming the key.
ComputePrecision ParseComputePrecision(const std::string& name);
std::string ComputePrecisionName(ComputePrecision precision);

// Applies system.precision. bf16 on a CPU without AVX-512 (BW, VL, DQ: what oneDNN's bf16 kernels need) is
// an error: LibTorch would fall back to a reference bf16 convolution many times slower than fp32.
// `rayfusion info` says whether the CPU has native bf16 (SystemInfo::bf16).
void SetComputePrecision(ComputePrecision precision);
ComputePrecision GetComputePrecision();

// Sets the precision for a scope (tests), restoring the previous one.
using ComputePrecisionGuard = ScopedSetting<ComputePrecision, &GetComputePrecision, &SetComputePrecision>;

// Within its scope this thread's convolutions run in fp32 whatever system.precision says: for the layers
// whose input bf16 would quantise too coarsely. The RGB-D encoder's first conv reads the sparse depth in
// metres, and bf16's 8-bit mantissa rounds 10 m to 4 cm steps (an fp32-trained model lost 10 % MAE in
// bf16 before this; docs/history/real-data-ablations.md). Backward follows what forward ran.
class Fp32Scope : NonCopyable {
 public:
  Fp32Scope();
  ~Fp32Scope();
};

// True when a float32 CPU activation x is to be computed in bf16 without gradients: system.precision=bf16,
// no Fp32Scope, no autograd, not tracing. The U-Net then casts its input to bf16 once and keeps its
// activations bf16 from conv to conv (each conv's cast in and out took ~40 ms of a 384 x 512 frame).
bool InferenceInBf16(const torch::Tensor& x);

// F::conv2d / F::conv3d at the compute precision: in bf16, input, weight and bias are cast to bf16 and
// the result back to the input's type (fp32), keeping the input's memory format; except for convs that do
// too little work per element for bf16 to pay for those casts (1x1 convs of a few dozen channels, e.g.
// the fusion's projections: under 64 flop per element cast), which run in fp32. A bf16 input with fp32
// weights (an activation already in bf16, above) runs in bf16 and stays bf16. fp32 (or a non-float32
// input, or under the TorchScript tracer): F::conv2d / F::conv3d (a batch-1 conv2d of at most
// 20480 input elements with a width-1 kernel runs with its columns as the batch, so that LibTorch gives
// it to oneDNN rather than its slow native kernel: the same sums).
torch::Tensor PrecisionConv2d(const torch::Tensor& x, const torch::Tensor& weight,
                              torch::nn::functional::Conv2dFuncOptions options = {});
torch::Tensor PrecisionConv3d(const torch::Tensor& x, const torch::Tensor& weight,
                              torch::nn::functional::Conv3dFuncOptions options = {});
// The type PrecisionConv2d / 3d computes this conv in: bf16 or x's own.
torch::ScalarType ConvComputeType(const torch::Tensor& x, const torch::Tensor& weight);

// act(PrecisionConv2d(x, weight, options) [+ accumulate]), in x's type: conv, bias, accumulation and
// activation as one oneDNN primitive where FusedConv2dApplies (inference: fused_conv.h), else the separate
// ops (PrecisionConv2d, add_, the in-place activation: training, export). Pass `accumulate` (the output's
// shape) in ConvComputeType so that it needs no conversion: the fused conv then writes the result into it.
torch::Tensor PrecisionConv2dActivation(const torch::Tensor& x, const torch::Tensor& weight,
                                        const torch::nn::functional::Conv2dFuncOptions& options,
                                        ConvActivation activation, const torch::Tensor& accumulate = {});
// A Conv2d / Conv3d module's forward at the compute precision (its own padding, stride, bias).
torch::Tensor PrecisionConv(const torch::nn::Conv2d& conv, const torch::Tensor& x);
torch::Tensor PrecisionConv(const torch::nn::Conv3d& conv, const torch::Tensor& x);
// act(PrecisionConv(conv, x)), fused at inference (PrecisionConv2dActivation).
torch::Tensor PrecisionConvActivation(const torch::nn::Conv2d& conv, const torch::Tensor& x, ConvActivation activation);

}  // namespace rayfusion
