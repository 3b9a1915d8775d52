#include "train/cpu_rng_state.h"

#include <ATen/CPUGeneratorImpl.h>

#include <mutex>

namespace rayfusion {

torch::Tensor CpuRngState() {
  auto generator = at::detail::getDefaultCPUGenerator();
  std::lock_guard<std::mutex> lock(generator.mutex());
  return generator.get_state();
}

void SetCpuRngState(const torch::Tensor& state) {
  auto generator = at::detail::getDefaultCPUGenerator();
  std::lock_guard<std::mutex> lock(generator.mutex());
  generator.set_state(state);
}

}  // namespace rayfusion
