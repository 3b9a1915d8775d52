#include "models/cpu_kernels.h"

#include <ATen/Parallel.h>
#include <ATen/record_function.h>

#include <algorithm>
#if defined(__x86_64__)
#include <immintrin.h>
#endif
#include <array>
#include <cmath>
#include <vector>

#include "core/error.h"
#include "models/cpu_kernel_math.h"
#include "models/kernels/kernel_path.h"
#include "models/kernels/tensor_access.h"
#include "models/kernels/vec.h"

namespace rayfusion {

bool UseCpuInferenceKernel(const torch::Tensor& q) { return kernels::InferenceKernelFits(q); }

bool UseCpuVolumeInferenceKernel(const torch::Tensor& t) { return kernels::InferenceKernelFits(t, /*bf16=*/true); }


}  // namespace rayfusion
