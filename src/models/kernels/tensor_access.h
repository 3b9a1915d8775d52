// How the CPU kernels (kernels/*.cc) read and write tensors: raw bf16 bits, float copies in the layout a
// kernel reads, and the profiler's name for a kernel call.
#pragma once

#include <ATen/record_function.h>
#include <torch/torch.h>

#include <cstdint>
#include <vector>

namespace rayfusion {
namespace kernels {

// A bf16 tensor's elements as their raw bits (c10::BFloat16 is one uint16_t).
inline uint16_t* Bf16Bits(const torch::Tensor& t) {
  static_assert(sizeof(c10::BFloat16) == sizeof(uint16_t), "c10::BFloat16 is 16 bits");
  return reinterpret_cast<uint16_t*>(t.data_ptr<c10::BFloat16>());
}

// A float copy in channels-last layout unless t is one already.
inline torch::Tensor ChannelsLastFloat(const torch::Tensor& t) {
  return t.to(torch::kFloat32).contiguous(at::MemoryFormat::ChannelsLast);
}

// A contiguous float copy unless t is one already.
inline torch::Tensor ContiguousFloat(const torch::Tensor& t) { return t.to(torch::kFloat32).contiguous(); }

// The data of an optional tensor, or null.
template <typename T>
T* DataOrNull(const torch::Tensor& t) {
  return t.defined() ? t.data_ptr<T>() : nullptr;
}

}  // namespace kernels
}  // namespace rayfusion

// Names a kernel call for the profiler (OpProfile, op_profile.h, counts some ops' FLOPs from `inputs`).
#define RAYFUSION_RECORD_KERNEL(name, ...)                       \
  const std::vector<c10::IValue> profiled_inputs_ = {__VA_ARGS__}; \
  RECORD_FUNCTION(name, profiled_inputs_)
