#include "models/fused_conv.h"

#include <ATen/record_function.h>

#include <memory>
#include <mutex>
#include <string>
#include <unordered_map>

#include "core/error.h"
#include "models/kernels/kernel_path.h"
#include "models/kernels/volume_ops.h"

#if RAYFUSION_HAVE_ONEDNN
#include <oneapi/dnnl/dnnl.hpp>
#endif

namespace rayfusion {

namespace F = torch::nn::functional;

ConvActivation ConvActivationOf(NormActivation activation) {
  return activation == NormActivation::kElu ? ConvActivation::kElu : ConvActivation::kRelu;
}

torch::Tensor& ActivateInPlace(torch::Tensor& y, ConvActivation activation) {
  if (activation == ConvActivation::kRelu) return y.relu_();
  if (activation == ConvActivation::kElu) return kernels::EluInPlace(y);
  return y;
}

namespace {

const torch::ExpandingArray<2>* ExplicitPadding(const F::Conv2dFuncOptions& options) {
  return c10::get_if<torch::ExpandingArray<2>>(&options.padding());
}

std::vector<int64_t> OutputSize(const torch::Tensor& x, const torch::Tensor& weight, const F::Conv2dFuncOptions& o) {
  const auto& pad = **ExplicitPadding(o);
  std::vector<int64_t> out = {x.size(0), weight.size(0), 0, 0};
  for (int d = 0; d < 2; ++d) {
    const int64_t span = (*o.dilation())[d] * (weight.size(2 + d) - 1) + 1;
    out[2 + d] = (x.size(2 + d) + 2 * pad[d] - span) / (*o.stride())[d] + 1;
  }
  return out;
}

}  // namespace

torch::Tensor UnfusedConv2d(const torch::Tensor& x, const torch::Tensor& weight, const F::Conv2dFuncOptions& options,
                            ConvActivation activation, const torch::Tensor& accumulate) {
  torch::Tensor y = F::conv2d(x, weight, options);
  if (accumulate.defined()) y = y + accumulate;
  if (activation == ConvActivation::kElu) return torch::elu(y);
  if (activation == ConvActivation::kRelu) return torch::relu(y);
  return y;
}

#if RAYFUSION_HAVE_ONEDNN

namespace {

using dnnl::memory;

memory::data_type DnnlType(const torch::Tensor& t) {
  return t.scalar_type() == torch::kBFloat16 ? memory::data_type::bf16 : memory::data_type::f32;
}

memory::dims Dims(c10::IntArrayRef a) { return memory::dims(a.begin(), a.end()); }

// A oneDNN view of a tensor, no copy. Dense layouts by their tag, not their strides: a dense tensor
// narrowed from a larger one keeps the larger one's stride on a size-1 dimension, and oneDNN's kernels
// take such a descriptor for a non-dense layout that only its reference implementation runs (~100x
// slower, seen for the fusion's 1 x 32 x 4 x P feed-forward input).
memory::desc DescOf(const torch::Tensor& t) {
  if (t.dim() == 4 && t.is_contiguous(at::MemoryFormat::ChannelsLast))
    return memory::desc(Dims(t.sizes()), DnnlType(t), memory::format_tag::acdb);
  if (t.is_contiguous()) {
    static const memory::format_tag plain[] = {memory::format_tag::a, memory::format_tag::ab, memory::format_tag::abc,
                                               memory::format_tag::abcd};
    RAYFUSION_CHECK(t.dim() >= 1 && t.dim() <= 4, "fused conv: a ", t.dim(), "-D operand");
    return memory::desc(Dims(t.sizes()), DnnlType(t), plain[t.dim() - 1]);
  }
  return memory::desc(Dims(t.sizes()), DnnlType(t), Dims(t.strides()));
}

dnnl::engine& CpuEngine() {
  static dnnl::engine engine(dnnl::engine::kind::cpu, 0);
  return engine;
}

// One primitive per problem (shapes, strides, types, post-ops): creating a primitive descriptor costs tens
// of microseconds of oneDNN's dispatch, ~75 convolutions per frame.
struct FusedConvPrimitive {
  dnnl::convolution_forward::primitive_desc pd;
  dnnl::convolution_forward conv;
  memory::desc user_weights;
  bool reorder_weights = false;
  dnnl::reorder weights_reorder;
};

std::string ProblemKey(const torch::Tensor& x, const torch::Tensor& w, const torch::Tensor& bias,
                       const torch::Tensor& dst, const F::Conv2dFuncOptions& o, ConvActivation act, bool sum) {
  std::string key;
  auto add = [&](c10::IntArrayRef a) {
    for (int64_t v : a) key += std::to_string(v) + ',';
    key += ';';
  };
  add(x.sizes()); add(x.strides()); add(w.sizes()); add(w.strides()); add(dst.strides());
  add(*o.stride()); add(**ExplicitPadding(o)); add(*o.dilation());
  key += std::to_string(static_cast<int>(x.scalar_type())) + ',' +
         std::to_string(bias.defined() ? static_cast<int>(bias.scalar_type()) : -1) + ',' +
         std::to_string(static_cast<int>(act)) + ',' + (sum ? "s" : "-");
  return key;
}

std::shared_ptr<FusedConvPrimitive> MakePrimitive(const torch::Tensor& x, const torch::Tensor& w,
                                                  const torch::Tensor& bias, const torch::Tensor& dst,
                                                  const F::Conv2dFuncOptions& o, ConvActivation act, bool sum) {
  const auto& pad = **ExplicitPadding(o);
  const memory::dims strides = {(*o.stride())[0], (*o.stride())[1]};
  const memory::dims dilates = {(*o.dilation())[0] - 1, (*o.dilation())[1] - 1};  // oneDNN counts from 0
  const memory::dims padding = {pad[0], pad[1]};
  // The weights in whatever layout oneDNN's kernel wants (reordered per call: they are small, and the
  // batch norm folded into them may change between calls).
  const memory::desc any_weights(Dims(w.sizes()), DnnlType(w), memory::format_tag::any);
  const memory::desc src = DescOf(x), out = DescOf(dst);
  auto desc = bias.defined()
                  ? dnnl::convolution_forward::desc(dnnl::prop_kind::forward_inference, dnnl::algorithm::convolution_direct,
                                                    src, any_weights, DescOf(bias), out, strides, dilates, padding, padding)
                  : dnnl::convolution_forward::desc(dnnl::prop_kind::forward_inference, dnnl::algorithm::convolution_direct,
                                                    src, any_weights, out, strides, dilates, padding, padding);
  dnnl::post_ops post_ops;
  if (sum) post_ops.append_sum(1.0f);
  if (act == ConvActivation::kElu) post_ops.append_eltwise(1.0f, dnnl::algorithm::eltwise_elu, 1.0f, 0.0f);
  if (act == ConvActivation::kRelu) post_ops.append_eltwise(1.0f, dnnl::algorithm::eltwise_relu, 0.0f, 0.0f);
  dnnl::primitive_attr attr;
  attr.set_post_ops(post_ops);
  // The scratchpad from LibTorch's (caching) allocator, as LibTorch itself runs oneDNN: oneDNN's own would
  // allocate and first-touch it on every call.
  attr.set_scratchpad_mode(dnnl::scratchpad_mode::user);
  auto p = std::make_shared<FusedConvPrimitive>();
  p->pd = dnnl::convolution_forward::primitive_desc(desc, attr, CpuEngine());
  p->conv = dnnl::convolution_forward(p->pd);
  p->user_weights = DescOf(w);
  p->reorder_weights = p->pd.weights_desc() != p->user_weights;
  if (p->reorder_weights) {
    p->weights_reorder = dnnl::reorder(dnnl::reorder::primitive_desc(CpuEngine(), p->user_weights, CpuEngine(),
                                                                     p->pd.weights_desc()));
  }
  return p;
}

std::shared_ptr<FusedConvPrimitive> CachedPrimitive(const torch::Tensor& x, const torch::Tensor& w,
                                                    const torch::Tensor& bias, const torch::Tensor& dst,
                                                    const F::Conv2dFuncOptions& o, ConvActivation act, bool sum) {
  static std::mutex mutex;
  static std::unordered_map<std::string, std::shared_ptr<FusedConvPrimitive>> cache;
  const std::string key = ProblemKey(x, w, bias, dst, o, act, sum);
  {
    std::lock_guard<std::mutex> lock(mutex);
    auto it = cache.find(key);
    if (it != cache.end()) return it->second;
  }
  auto p = MakePrimitive(x, w, bias, dst, o, act, sum);
  std::lock_guard<std::mutex> lock(mutex);
  if (cache.size() > 4096) cache.clear();  // many frame sizes in one process: bounded, rebuilt on demand
  return cache.emplace(key, std::move(p)).first->second;
}

void* Data(const torch::Tensor& t) { return t.data_ptr(); }

}  // namespace

bool FusedConvAvailable() { return true; }

std::string FusedConvLibrary() {
  const dnnl_version_t* v = dnnl_version();
  return StrCat("oneDNN ", v->major, ".", v->minor, ".", v->patch);
}

bool FusedConv2dApplies(const torch::Tensor& x, const torch::Tensor& weight, const F::Conv2dFuncOptions& options) {
  return kernels::InferenceOnlyForm(x) && x.dim() == 4 && weight.dim() == 4 &&
         weight.scalar_type() == x.scalar_type() && weight.device().is_cpu() && options.groups() == 1 &&
         ExplicitPadding(options) != nullptr && x.size(1) == weight.size(1) && x.numel() > 0;
}

namespace {

struct FusedConvOperands {
  torch::Tensor x, weight, bias;
  std::vector<int64_t> out_size;
};

FusedConvOperands Prepare(const torch::Tensor& x, const torch::Tensor& weight, const F::Conv2dFuncOptions& options) {
  RAYFUSION_CHECK(FusedConv2dApplies(x, weight, options), "fused conv: x ", x.sizes(), " ", x.scalar_type(),
                  " with weight ", weight.sizes(), " ", weight.scalar_type(),
                  " is not a one-group CPU inference conv of one type with explicit padding");
  FusedConvOperands o;
  // Channels-last: oneDNN's fastest layout on this kind of machine, and the one the model keeps.
  o.x = x.contiguous(at::MemoryFormat::ChannelsLast);
  o.weight = weight.contiguous(at::MemoryFormat::ChannelsLast);
  o.bias = options.bias();
  if (o.bias.defined()) {
    RAYFUSION_CHECK(o.bias.dim() == 1 && o.bias.size(0) == weight.size(0), "fused conv: bias ", o.bias.sizes(), " for ",
                    weight.size(0), " output channels");
    o.bias = o.bias.to(torch::kFloat32).contiguous();  // oneDNN adds an fp32 bias to a bf16 conv's fp32 sums
  }
  o.out_size = OutputSize(o.x, o.weight, options);
  RAYFUSION_CHECK(o.out_size[2] > 0 && o.out_size[3] > 0, "fused conv: input ", x.sizes(),
                  " is smaller than the kernel ", weight.sizes());
  return o;
}

}  // namespace

std::string FusedConv2dImplementation(const torch::Tensor& x_in, const torch::Tensor& weight_in,
                                      const F::Conv2dFuncOptions& options, ConvActivation activation, bool accumulate) {
  const FusedConvOperands o = Prepare(x_in, weight_in, options);
  const torch::Tensor dst = torch::empty(o.out_size, o.x.options().memory_format(at::MemoryFormat::ChannelsLast));
  return CachedPrimitive(o.x, o.weight, o.bias, dst, options, activation, accumulate)->pd.impl_info_str();
}

torch::Tensor FusedConv2dCpu(const torch::Tensor& x_in, const torch::Tensor& weight_in, const F::Conv2dFuncOptions& options,
                             ConvActivation activation, torch::Tensor accumulate) {
  const FusedConvOperands o = Prepare(x_in, weight_in, options);
  const torch::Tensor &x = o.x, &weight = o.weight, &bias = o.bias;
  const std::vector<int64_t>& out_size = o.out_size;
  const bool sum = accumulate.defined();
  torch::Tensor dst;
  if (sum) {
    RAYFUSION_CHECK(accumulate.sizes() == c10::IntArrayRef(out_size) && accumulate.scalar_type() == x.scalar_type(),
                    "fused conv: the accumulated output ", accumulate.sizes(), " ", accumulate.scalar_type(),
                    " is not the conv's ", c10::IntArrayRef(out_size), " ", x.scalar_type());
    dst = accumulate.is_contiguous(at::MemoryFormat::ChannelsLast) ? accumulate
                                                                  : accumulate.contiguous(at::MemoryFormat::ChannelsLast);
  } else {
    dst = torch::empty(out_size, x.options().memory_format(at::MemoryFormat::ChannelsLast));
  }
  // Named for OpProfile (op_profile.h), which counts its FLOPs from the weight and the output.
  RECORD_FUNCTION("rayfusion::conv2d_activation", std::vector<c10::IValue>({x, weight, dst}));
  try {
    const auto p = CachedPrimitive(x, weight, bias, dst, options, activation, sum);
    thread_local dnnl::stream stream(CpuEngine());
    memory weights(p->user_weights, CpuEngine(), Data(weight));
    torch::Tensor reordered;
    if (p->reorder_weights) {
      reordered = torch::empty({static_cast<int64_t>(p->pd.weights_desc().get_size())}, x.options().dtype(torch::kUInt8));
      memory blocked(p->pd.weights_desc(), CpuEngine(), Data(reordered));
      p->weights_reorder.execute(stream, weights, blocked);
      weights = blocked;
    }
    std::unordered_map<int, memory> args = {{DNNL_ARG_SRC, memory(p->pd.src_desc(), CpuEngine(), Data(x))},
                                            {DNNL_ARG_WEIGHTS, weights},
                                            {DNNL_ARG_DST, memory(p->pd.dst_desc(), CpuEngine(), Data(dst))}};
    if (bias.defined()) args.emplace(DNNL_ARG_BIAS, memory(p->pd.bias_desc(), CpuEngine(), Data(bias)));
    const auto scratchpad_bytes = static_cast<int64_t>(p->pd.scratchpad_desc().get_size());
    torch::Tensor scratchpad;
    if (scratchpad_bytes > 0) {
      scratchpad = torch::empty({scratchpad_bytes}, x.options().dtype(torch::kUInt8));
      args.emplace(DNNL_ARG_SCRATCHPAD, memory(p->pd.scratchpad_desc(), CpuEngine(), Data(scratchpad)));
    }
    p->conv.execute(stream, args);
    stream.wait();
  } catch (const dnnl::error& e) {
    throw Error(StrCat("fused conv: oneDNN refused x ", x.sizes(), " ", x.scalar_type(), " with weight ",
                       weight.sizes(), ": ", e.what()));
  }
  if (sum && !dst.is_same(accumulate)) accumulate.copy_(dst);
  return sum ? accumulate : dst;
}

#else  // built without oneDNN's headers: FusedConv2dApplies is false, so the model runs the separate ops

bool FusedConvAvailable() { return false; }

std::string FusedConvLibrary() { return ""; }

std::string FusedConv2dImplementation(const torch::Tensor&, const torch::Tensor&, const F::Conv2dFuncOptions&,
                                      ConvActivation, bool) {
  return "";
}

bool FusedConv2dApplies(const torch::Tensor&, const torch::Tensor&, const F::Conv2dFuncOptions&) { return false; }

torch::Tensor FusedConv2dCpu(const torch::Tensor&, const torch::Tensor&, const F::Conv2dFuncOptions&, ConvActivation,
                             torch::Tensor) {
  Fail("fused conv: this build has no oneDNN (install libdnnl-dev and reconfigure); FusedConv2dApplies is false");
}

#endif

}  // namespace rayfusion
