#include "models/kernels/trilinear_sampling.h"

#include <ATen/Parallel.h>

#include <algorithm>
#include <vector>

#include "core/error.h"
#include "models/kernels/kernel_path.h"
#include "models/kernels/tensor_access.h"
#include "models/kernels/vec.h"

namespace rayfusion {
namespace kernels {

namespace {

namespace F = torch::nn::functional;

// ---- Problem.

// T: float, or uint16_t for a bf16 volume and output (raw bits).
template <typename T>
struct SamplingProblem {
  const T* volume;      // B x D x h x w x C
  const float* coords;  // voxels x 3
  const bool* valid;    // voxels
  T* out;               // voxels x C, written whole (zeros where nothing is sampled)
  int64_t D, h, w, C, per_batch;
};

// The backward's: each valid voxel's C gradients go to its 8 corners with the forward's weights, into
// grad_volume (B x D x h x w x C; one buffer per thread, as neighbouring output voxels share corners).
struct SamplingGradProblem {
  const float* grad_out;  // voxels x C
  const float* coords;    // voxels x 3
  const bool* valid;      // voxels
  int64_t D, h, w, C, per_batch;
};

// ---- Scalar loop.

// f(voxel, weight) for each of the 8 corners of the trilinear tap at (x, y, z) (voxels of a D x h x w
// grid) that lies inside the grid with a non-zero weight: voxel = (z h + y) w + x, zeros padding. Shared
// by the sampling and its backward, so that both see the same corners and weights.
template <typename Fn>
inline __attribute__((always_inline)) void ForEachTrilinearCorner(float x, float y, float z, int64_t D, int64_t h,
                                                                  int64_t w, Fn&& f) {
  const float fx = __builtin_floorf(x), fy = __builtin_floorf(y), fz = __builtin_floorf(z);
  const int64_t x0 = static_cast<int64_t>(fx), y0 = static_cast<int64_t>(fy), z0 = static_cast<int64_t>(fz);
  const float tx = x - fx, ty = y - fy, tz = z - fz;
  for (int corner = 0; corner < 8; ++corner) {
    const int64_t xi = x0 + (corner & 1), yi = y0 + ((corner >> 1) & 1), zi = z0 + ((corner >> 2) & 1);
    if (xi < 0 || xi >= w || yi < 0 || yi >= h || zi < 0 || zi >= D) continue;
    const float weight = ((corner & 1) ? tx : 1.0f - tx) * (((corner >> 1) & 1) ? ty : 1.0f - ty) *
                         (((corner >> 2) & 1) ? tz : 1.0f - tz);
    if (weight == 0.0f) continue;
    f((zi * h + yi) * w + xi, weight);
  }
}

// Output voxels [begin, end), each summed in acc (C floats) and written once: no separate zeroing pass
// over the output.
template <typename T>
inline __attribute__((always_inline)) void SampleVoxelsLoop(const SamplingProblem<T>& pr, int64_t begin, int64_t end,
                                                            float* acc) {
  const int64_t D = pr.D, h = pr.h, w = pr.w, C = pr.C;
  for (int64_t n = begin; n < end; ++n) {
    std::fill(acc, acc + C, 0.0f);
    if (pr.valid[n]) {
      const T* volume = pr.volume + (n / pr.per_batch) * D * h * w * C;
      ForEachTrilinearCorner(pr.coords[3 * n], pr.coords[3 * n + 1], pr.coords[3 * n + 2], D, h, w,
                             [&](int64_t voxel, float weight) {
                               const T* src = volume + voxel * C;
                               for (int64_t c = 0; c < C; ++c) acc[c] += weight * math::AsFloat(src[c]);
                             });
    }
    T* o = pr.out + n * C;
    for (int64_t c = 0; c < C; ++c) math::StoreAs(acc[c], o + c);
  }
}

// Backward of SampleVoxelsLoop for output voxels [begin, end), into this thread's grad_volume.
inline __attribute__((always_inline)) void SampleVoxelsBackwardLoop(const SamplingGradProblem& pr, float* grad_volume,
                                                                    int64_t begin, int64_t end) {
  const int64_t D = pr.D, h = pr.h, w = pr.w, C = pr.C;
  for (int64_t n = begin; n < end; ++n) {
    if (!pr.valid[n]) continue;
    const float* g = pr.grad_out + n * C;
    float* grad = grad_volume + (n / pr.per_batch) * D * h * w * C;
    ForEachTrilinearCorner(pr.coords[3 * n], pr.coords[3 * n + 1], pr.coords[3 * n + 2], D, h, w,
                           [&](int64_t voxel, float weight) {
                             float* dst = grad + voxel * C;
                             for (int64_t c = 0; c < C; ++c) dst[c] += weight * g[c];  // vectorises over channels
                           });
  }
}

template <typename T>
RAYFUSION_SCALAR_LOOP void SampleVoxelsScalar(const SamplingProblem<T>& pr, int64_t begin, int64_t end, float* acc) {
  SampleVoxelsLoop(pr, begin, end, acc);
}
RAYFUSION_SCALAR_LOOP void SampleVoxelsBackwardScalar(const SamplingGradProblem& pr, float* grad_volume, int64_t begin,
                                                      int64_t end) {
  SampleVoxelsBackwardLoop(pr, grad_volume, begin, end);
}

// ---- Vector loop: the scalar loop compiled per CPU target, vectorised over the channels by GCC.

template <typename T>
RAYFUSION_CPU_CLONES void SampleVoxels(const SamplingProblem<T>& pr, int64_t begin, int64_t end, float* acc) {
  SampleVoxelsLoop(pr, begin, end, acc);
}
RAYFUSION_CPU_CLONES void SampleVoxelsBackward(const SamplingGradProblem& pr, float* grad_volume, int64_t begin,
                                               int64_t end) {
  SampleVoxelsBackwardLoop(pr, grad_volume, begin, end);
}

// ---- Forward.

void CheckCoordinates(const char* what, const torch::Tensor& coords, const torch::Tensor& valid, int64_t batch) {
  RAYFUSION_CHECK(coords.dim() == 5 && coords.size(4) == 3 && coords.size(0) == batch &&
                      valid.sizes() == coords.sizes().slice(0, 4),
                  what, ": expected coords B x D' x h' x w' x 3 and valid B x D' x h' x w' for a batch of ", batch,
                  ", got ", coords.sizes(), ", ", valid.sizes());
}

// volume B x C x D x h x w (any layout; read channels-last), coords B x D' x h' x w' x 3.
torch::Tensor SampleVolumeTrilinearCpu(const torch::Tensor& volume_in, const torch::Tensor& coords_in,
                                       const torch::Tensor& valid_in, KernelPath path) {
  RAYFUSION_CHECK(volume_in.dim() == 5, "volume sampling kernel: expected a volume B x C x D x h x w, got ",
                  volume_in.sizes());
  CheckCoordinates("volume sampling kernel", coords_in, valid_in, volume_in.size(0));
  const int64_t B = volume_in.size(0), C = volume_in.size(1), D = volume_in.size(2), h = volume_in.size(3),
                w = volume_in.size(4);
  const int64_t Do = coords_in.size(1), ho = coords_in.size(2), wo = coords_in.size(3);
  // B x D x h x w x C contiguous: the C channels of a voxel are adjacent. A bf16 volume (bf16 inference)
  // is read and sampled as it is, into a bf16 output; anything else as float.
  const bool bf16 = volume_in.scalar_type() == torch::kBFloat16;
  const torch::Tensor volume = (bf16 ? volume_in : volume_in.to(torch::kFloat32)).permute({0, 2, 3, 4, 1}).contiguous();
  const torch::Tensor coords = coords_in.to(torch::kFloat32).contiguous();
  const torch::Tensor valid = valid_in.to(torch::kBool).contiguous();
  torch::Tensor out = torch::empty({B, Do, ho, wo, C}, volume.options());
  const float* cp = coords.data_ptr<float>();
  const bool* mp = valid.data_ptr<bool>();
  const int64_t voxels = B * Do * ho * wo, per_batch = Do * ho * wo;
  auto sample = [&](const auto& problem) {
    at::parallel_for(0, voxels, 256, [&](int64_t begin, int64_t end) {
      std::vector<float> acc(static_cast<size_t>(C));
      if (path == KernelPath::kVector) {
        SampleVoxels(problem, begin, end, acc.data());
      } else {
        SampleVoxelsScalar(problem, begin, end, acc.data());
      }
    });
  };
  if (bf16) {
    sample(SamplingProblem<uint16_t>{Bf16Bits(volume), cp, mp, Bf16Bits(out), D, h, w, C, per_batch});
  } else {
    sample(SamplingProblem<float>{volume.data_ptr<float>(), cp, mp, out.data_ptr<float>(), D, h, w, C, per_batch});
  }
  return out.permute({0, 4, 1, 2, 3});
}

// ---- Backward.

// The gradient of SampleVolumeTrilinearCpu's result for the volume (of sizes volume_sizes), given the
// result's gradient grad_out (B x C x D' x h' x w'). Returns B x C x D x h x w, ChannelsLast3d. (No
// gradient for the coordinates: the alignment's come from poses and intrinsics.)
torch::Tensor SampleVolumeTrilinearBackwardCpu(const torch::Tensor& grad_out_in, const torch::Tensor& coords_in,
                                               const torch::Tensor& valid_in, at::IntArrayRef volume_sizes,
                                               KernelPath path) {
  RAYFUSION_CHECK(volume_sizes.size() == 5 && grad_out_in.dim() == 5 && grad_out_in.size(0) == volume_sizes[0] &&
                      grad_out_in.size(1) == volume_sizes[1] &&
                      grad_out_in.sizes().slice(2) == coords_in.sizes().slice(1, 3),
                  "volume sampling backward kernel: expected the output gradient B x C x D' x h' x w' for a volume ",
                  volume_sizes, " and coords ", coords_in.sizes(), ", got ", grad_out_in.sizes());
  CheckCoordinates("volume sampling backward kernel", coords_in, valid_in, volume_sizes[0]);
  RAYFUSION_RECORD_KERNEL("rayfusion::sample_volume_trilinear_backward", grad_out_in);
  const int64_t B = volume_sizes[0], C = volume_sizes[1], D = volume_sizes[2], h = volume_sizes[3], w = volume_sizes[4];
  const int64_t Do = coords_in.size(1), ho = coords_in.size(2), wo = coords_in.size(3);
  const torch::Tensor grad_out = grad_out_in.to(torch::kFloat32).permute({0, 2, 3, 4, 1}).contiguous();  // voxels x C
  const torch::Tensor coords = coords_in.to(torch::kFloat32).contiguous();
  const torch::Tensor valid = valid_in.to(torch::kBool).contiguous();
  const int threads = std::max(1, at::get_num_threads());
  const int64_t volume_numel = B * D * h * w * C;
  torch::Tensor per_thread = torch::zeros({threads, volume_numel}, grad_out.options());
  const SamplingGradProblem problem{grad_out.data_ptr<float>(), coords.data_ptr<float>(), valid.data_ptr<bool>(), D, h,
                                    w, C, Do * ho * wo};
  float* buffers = per_thread.data_ptr<float>();
  at::parallel_for(0, B * Do * ho * wo, 256, [&](int64_t begin, int64_t end) {
    const int tid = at::get_thread_num();
    RAYFUSION_CHECK(tid >= 0 && tid < threads, "volume sampling backward kernel: thread ", tid, " of ", threads);
    if (path == KernelPath::kVector) {
      SampleVoxelsBackward(problem, buffers + tid * volume_numel, begin, end);
    } else {
      SampleVoxelsBackwardScalar(problem, buffers + tid * volume_numel, begin, end);
    }
  });
  // B x D x h x w x C -> B x C x D x h x w with channels-last strides.
  return (threads == 1 ? per_thread[0] : per_thread.sum(0)).view({B, D, h, w, C}).permute({0, 4, 1, 2, 3});
}

using torch::autograd::AutogradContext;
using torch::autograd::tensor_list;

// The kernels with their gradient for the volume (coords and valid carry none).
class SampleVolumeFunction : public torch::autograd::Function<SampleVolumeFunction> {
 public:
  static torch::Tensor forward(AutogradContext* ctx, const torch::Tensor& volume, const torch::Tensor& coords,
                               const torch::Tensor& valid, int64_t path) {
    ctx->saved_data["coords"] = coords;
    ctx->saved_data["valid"] = valid;
    ctx->saved_data["volume_sizes"] = volume.sizes().vec();
    ctx->saved_data["path"] = path;
    return SampleVolumeTrilinearCpu(volume, coords, valid, static_cast<KernelPath>(path));
  }

  static tensor_list backward(AutogradContext* ctx, tensor_list grad_outputs) {
    const std::vector<int64_t> sizes = ctx->saved_data["volume_sizes"].toIntVector();
    return {SampleVolumeTrilinearBackwardCpu(grad_outputs[0], ctx->saved_data["coords"].toTensor(),
                                             ctx->saved_data["valid"].toTensor(), sizes,
                                             static_cast<KernelPath>(ctx->saved_data["path"].toInt())),
            torch::Tensor(), torch::Tensor(), torch::Tensor()};
  }
};

// ---- Torch-op reference.

// align_corners = true: normalised -1 / +1 are the centres of the first / last voxel, so c -> 2c/(n-1)-1
// maps integer voxel coordinates exactly. Invalid voxels are sent far outside (zeros padding), and the
// mask makes "outside" exactly 0 (zeros padding alone leaves partial values at the frustum border).
torch::Tensor SampleVolumeTrilinearTorchOps(const torch::Tensor& volume, const torch::Tensor& x, const torch::Tensor& y,
                                            const torch::Tensor& z, const torch::Tensor& valid) {
  const int64_t D = volume.size(2), h = volume.size(3), w = volume.size(4);
  auto normalise = [](const torch::Tensor& c, int64_t size) {
    return c * (2.0 / static_cast<double>(std::max<int64_t>(size - 1, 1))) - 1.0;
  };
  const torch::Tensor far = torch::full_like(z, -3.0);
  const torch::Tensor grid = torch::stack({torch::where(valid, normalise(x, w), far),
                                           torch::where(valid, normalise(y, h), far),
                                           torch::where(valid, normalise(z, D), far)},
                                          -1)
                                 .to(volume.scalar_type());
  const torch::Tensor sampled = F::grid_sample(
      volume, grid, F::GridSampleFuncOptions().mode(torch::kBilinear).padding_mode(torch::kZeros).align_corners(true));
  return sampled * valid.unsqueeze(1).to(volume.scalar_type());
}

}  // namespace

// ---- The op.

torch::Tensor SampleVolumeTrilinear(const torch::Tensor& volume, const torch::Tensor& x, const torch::Tensor& y,
                                    const torch::Tensor& z, const torch::Tensor& valid) {
  RAYFUSION_CHECK(volume.dim() == 5 && x.dim() == 4 && x.sizes() == y.sizes() && x.sizes() == z.sizes() &&
                      valid.sizes() == x.sizes() && x.size(0) == volume.size(0),
                  "volume sampling: expected a volume B x C x D x h x w and coordinates and valid B x D' x h' x w', "
                  "got ", volume.sizes(), ", ", x.sizes(), ", ", y.sizes(), ", ", z.sizes(), ", ", valid.sizes());
  const bool coords_need_grad = x.requires_grad() || y.requires_grad() || z.requires_grad();
  const bool inference = InferenceKernelFits(volume, /*bf16=*/true);
  const bool training = !inference && TrainingKernelFits(volume) && !coords_need_grad;
  const KernelPath path = PathWhere(inference || training);
  if (path == KernelPath::kTorchOps) return SampleVolumeTrilinearTorchOps(volume, x, y, z, valid);
  const torch::Tensor coords = torch::stack({x, y, z}, -1);
  if (inference) return SampleVolumeTrilinearCpu(volume, coords, valid, path);
  return SampleVolumeFunction::apply(volume, coords, valid, static_cast<int64_t>(path));
}

}  // namespace kernels
}  // namespace rayfusion
