#include "models/compute_precision.h"

#include <torch/csrc/jit/frontend/tracer.h>

#include <atomic>

#include "core/error.h"
#include "core/system_info.h"
#include "models/kernels/kernel_path.h"

namespace rayfusion {

namespace F = torch::nn::functional;

namespace {

std::atomic<ComputePrecision> current_precision{ComputePrecision::kFp32};
thread_local int fp32_scopes = 0;  // Fp32Scope nesting on this thread

bool UseBf16(const torch::Tensor& x) {
  return current_precision == ComputePrecision::kBf16 && fp32_scopes == 0 && x.scalar_type() == torch::kFloat32 &&
         !torch::jit::tracer::isTracing();
}

torch::Tensor ToBf16(const torch::Tensor& t) { return t.defined() ? t.to(torch::kBFloat16) : t; }

// Whether a conv with this weight (Co x Ci x taps...) gains from bf16 once its fp32 input and output are
// cast: it needs 2 Ci Co taps / (Ci + Co) flop per element cast of at least kBf16FlopPerCastElement.
// Measured here: a cast each way costs ~1.1 ms per 6.3 M elements (384 x 512 volume), and oneDNN runs
// ~250 GFLOP/s in fp32 against ~500 in bf16, so bf16 saves time above ~90 flop per element. The fusion's
// 1x1 projections (32 flop per element for 32 -> 32, 51 for the feed-forward's 32 <-> 128) ran 2x slower
// in bf16 with their casts than in fp32; 3x3 and 3x1 convs (96 and more) gain.
constexpr double kBf16FlopPerCastElement = 64.0;
bool Bf16Pays(const torch::Tensor& weight) {
  const double co = static_cast<double>(weight.size(0)), ci = static_cast<double>(weight.size(1));
  const double taps = static_cast<double>(weight.numel()) / (co * ci);
  return 2.0 * ci * co * taps / (ci + co) >= kBf16FlopPerCastElement;
}

// LibTorch 1.13 runs a batch-1 conv of at most 20480 input elements on its native kernel (use_mkldnn in
// ConvUtils.h), whose backward took 11 ms for the coarsest depth-axis conv of training (1 x 96 x 2 x 48,
// kernel 3 x 1) where oneDNN takes a fraction of one. A width-1 kernel treats the W columns independently,
// so they may be the batch instead: the same sums, on oneDNN both ways.
bool ColumnsAsBatch(const torch::Tensor& x, const torch::Tensor& weight, const F::Conv2dFuncOptions& options) {
  const auto* padding = c10::get_if<torch::ExpandingArray<2>>(&options.padding());
  return x.dim() == 4 && x.size(0) == 1 && x.size(3) > 1 && x.numel() <= 20480 && weight.size(3) == 1 &&
         (*options.stride())[1] == 1 && padding != nullptr && (**padding)[1] == 0 && x.device().is_cpu() &&
         !torch::jit::tracer::isTracing();
}

torch::Tensor Conv2d(const torch::Tensor& x, const torch::Tensor& weight, const F::Conv2dFuncOptions& options) {
  if (!ColumnsAsBatch(x, weight, options)) return F::conv2d(x, weight, options);
  return F::conv2d(x.permute({3, 1, 2, 0}), weight, options).permute({3, 1, 2, 0}).contiguous(x.suggest_memory_format());
}

}  // namespace

Fp32Scope::Fp32Scope() { ++fp32_scopes; }
Fp32Scope::~Fp32Scope() { --fp32_scopes; }

ComputePrecision ParseComputePrecision(const std::string& name) {
  if (name == "fp32") return ComputePrecision::kFp32;
  if (name == "bf16") return ComputePrecision::kBf16;
  if (name == "auto") return GetSystemInfo().bf16 == "native" ? ComputePrecision::kBf16 : ComputePrecision::kFp32;
  Fail("config key 'system.precision': unknown '", name, "'; known: fp32, bf16, auto");
}

std::string ComputePrecisionName(ComputePrecision precision) {
  return precision == ComputePrecision::kBf16 ? "bf16" : "fp32";
}

void SetComputePrecision(ComputePrecision precision) {
  RAYFUSION_CHECK(precision != ComputePrecision::kBf16 || GetSystemInfo().bf16 != "no",
                  "system.precision=bf16: this CPU has no AVX-512 (BW, VL, DQ), which oneDNN's bf16 convolutions "
                  "need; LibTorch's fallback is many times slower than fp32. Use system.precision=fp32");
  current_precision = precision;
}

ComputePrecision GetComputePrecision() { return current_precision; }

bool InferenceInBf16(const torch::Tensor& x) {
  return UseBf16(x) && x.device().is_cpu() && !torch::GradMode::is_enabled();
}

namespace {

// The precision rule of PrecisionConv2d / 3d around `conv` (F::conv3d or Conv2d above). An input already
// in bf16 stays bf16 (its casts are no-ops).
bool ConvInBf16(const torch::Tensor& x, const torch::Tensor& weight) {
  const bool already_bf16 = x.scalar_type() == torch::kBFloat16 && weight.scalar_type() == torch::kFloat32;
  return already_bf16 || (UseBf16(x) && Bf16Pays(weight));
}

template <typename Options, typename Conv>
torch::Tensor ConvAtPrecision(const torch::Tensor& x, const torch::Tensor& weight, Options options, Conv conv) {
  if (!ConvInBf16(x, weight)) return conv(x, weight, options);
  options.bias(ToBf16(options.bias()));
  return conv(x.to(torch::kBFloat16), weight.to(torch::kBFloat16), options).to(x.scalar_type());
}

}  // namespace

torch::Tensor PrecisionConv2d(const torch::Tensor& x, const torch::Tensor& weight, F::Conv2dFuncOptions options) {
  return ConvAtPrecision(x, weight, std::move(options), Conv2d);
}

torch::ScalarType ConvComputeType(const torch::Tensor& x, const torch::Tensor& weight) {
  return ConvInBf16(x, weight) ? torch::kBFloat16 : x.scalar_type();
}

torch::Tensor PrecisionConv2dActivation(const torch::Tensor& x, const torch::Tensor& weight,
                                        const F::Conv2dFuncOptions& options, ConvActivation activation,
                                        const torch::Tensor& accumulate) {
  // Cast only for the fused conv: with gradients on (training in bf16) the cast would be wasted, and
  // PrecisionConv2d casts for itself.
  if (FusedConvAvailable() && kernels::InferenceOnlyForm(x)) {
    const torch::ScalarType type = ConvComputeType(x, weight);
    const torch::Tensor xc = x.to(type), wc = weight.to(type);
    if (FusedConv2dApplies(xc, wc, options)) {
      const torch::Tensor y =
          FusedConv2dCpu(xc, wc, options, activation, accumulate.defined() ? accumulate.to(type) : accumulate);
      return y.to(x.scalar_type());
    }
  }
  torch::Tensor y = PrecisionConv2d(x, weight, options);
  if (accumulate.defined()) y.add_(accumulate);
  return ActivateInPlace(y, activation);
}

torch::Tensor PrecisionConv3d(const torch::Tensor& x, const torch::Tensor& weight, F::Conv3dFuncOptions options) {
  return ConvAtPrecision(x, weight, std::move(options),
                         [](const torch::Tensor& v, const torch::Tensor& w, const F::Conv3dFuncOptions& o) {
                           return F::conv3d(v, w, o);
                         });
}

namespace {

template <typename Options, typename ModuleOptions>
Options FunctionalOptions(const ModuleOptions& o, const torch::Tensor& bias) {
  RAYFUSION_CHECK(c10::get_if<torch::enumtype::kZeros>(&o.padding_mode()) != nullptr,
                  "conv at the compute precision: only zero padding is supported");
  return Options().stride(o.stride()).padding(o.padding()).dilation(o.dilation()).groups(o.groups()).bias(bias);
}

}  // namespace

torch::Tensor PrecisionConv(const torch::nn::Conv2d& conv, const torch::Tensor& x) {
  return PrecisionConv2d(x, conv->weight, FunctionalOptions<F::Conv2dFuncOptions>(conv->options, conv->bias));
}

torch::Tensor PrecisionConvActivation(const torch::nn::Conv2d& conv, const torch::Tensor& x, ConvActivation activation) {
  return PrecisionConv2dActivation(x, conv->weight, FunctionalOptions<F::Conv2dFuncOptions>(conv->options, conv->bias),
                                   activation);
}

torch::Tensor PrecisionConv(const torch::nn::Conv3d& conv, const torch::Tensor& x) {
  return PrecisionConv3d(x, conv->weight, FunctionalOptions<F::Conv3dFuncOptions>(conv->options, conv->bias));
}

}  // namespace rayfusion
