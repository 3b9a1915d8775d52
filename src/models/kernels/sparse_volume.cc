#include "models/kernels/sparse_volume.h"

#include <ATen/Parallel.h>

#include <algorithm>
#include <cmath>

#include "core/error.h"
#include "models/cost_volume_builder.h"
#include "models/kernels/kernel_path.h"
#include "models/kernels/tensor_access.h"
#include "models/kernels/vec.h"

namespace rayfusion {
namespace kernels {

namespace {

// ---- Problem.

struct SparseVolumeProblem {
  const float* sparse;  // B x 1 x H x W
  float* volume;        // B x D x H/4 x W/4 x 32 (channels-last), zeros where no sample lands
  int64_t H, W, D;
  float d_min, step;  // planes at d_min + i step, i < D
};

// ---- Scalar loop: one write per sample of rows [begin, end) of the flattened B x H rows. As the torch
// ops, in float: (depth - d_min) / step, rounded half to even, clamped to the planes.
inline __attribute__((always_inline)) void SparseVolumeRowsLoop(const SparseVolumeProblem& pr, int64_t begin,
                                                                int64_t end) {
  const int64_t H = pr.H, W = pr.W, D = pr.D, h = H / 4, w = W / 4;
  const float last = static_cast<float>(D - 1);
  for (int64_t row = begin; row < end; ++row) {
    const int64_t b = row / H, Y = row % H;
    for (int64_t X = 0; X < W; ++X) {
      const float depth = pr.sparse[row * W + X];
      if (!(depth > 0.0f)) continue;
      const float coordinate = (depth - pr.d_min) / pr.step;
      const float index = std::min(std::max(std::nearbyint(coordinate), 0.0f), last);
      const float residual = std::min(std::max(coordinate - index, -0.5f), 0.5f);
      const int64_t k = (Y % 4) * 4 + X % 4, d = static_cast<int64_t>(index);
      float* voxel = pr.volume + (((b * D + d) * h + Y / 4) * w + X / 4) * 32;
      voxel[k] = 1.0f;
      voxel[16 + k] = residual;
    }
  }
}

RAYFUSION_SCALAR_LOOP void SparseVolumeRowsScalar(const SparseVolumeProblem& pr, int64_t begin, int64_t end) {
  SparseVolumeRowsLoop(pr, begin, end);
}

// ---- Vector loop: none to speak of (a scatter, one sample at a time); the same loop compiled as the
// baseline, where GCC may vectorise what it can.
void SparseVolumeRows(const SparseVolumeProblem& pr, int64_t begin, int64_t end) { SparseVolumeRowsLoop(pr, begin, end); }

// ---- Forward (no backward: the sparse depth is an input).

torch::Tensor SparseVolumeUnshuffleCpu(const torch::Tensor& sparse_depth_m, const DepthPlanes& planes, KernelPath path) {
  RAYFUSION_CHECK(sparse_depth_m.device().is_cpu() && sparse_depth_m.dim() == 4 && sparse_depth_m.size(1) == 1 &&
                      sparse_depth_m.size(2) % 4 == 0 && sparse_depth_m.size(3) % 4 == 0 && planes.size() > 0,
                  "sparse volume kernel: expected a CPU B x 1 x H x W map with H and W multiples of 4, got ",
                  sparse_depth_m.sizes());
  RAYFUSION_RECORD_KERNEL("rayfusion::sparse_volume_unshuffle", sparse_depth_m);
  const torch::Tensor sparse = ContiguousFloat(sparse_depth_m);
  const int64_t B = sparse.size(0), H = sparse.size(2), W = sparse.size(3), D = planes.size();
  // Channels-last, the layout the U-Net reads (an NCDHW volume cost it a 25 MB copy at 384 x 512).
  // (torch::zeros drops a memory format given in its options.)
  torch::Tensor volume =
      torch::empty({B, 32, D, H / 4, W / 4}, sparse.options().memory_format(at::MemoryFormat::ChannelsLast3d)).zero_();
  const SparseVolumeProblem problem{sparse.data_ptr<float>(), volume.data_ptr<float>(), H, W, D,
                                    static_cast<float>(planes.depth_min_m()), static_cast<float>(planes.step_m())};
  const auto rows = path == KernelPath::kVector ? &SparseVolumeRows : &SparseVolumeRowsScalar;
  at::parallel_for(0, B * H, 16, [&](int64_t begin, int64_t end) { rows(problem, begin, end); });
  return volume;
}

// ---- Torch-op reference: pixel_unshuffle of B x D x H x W gives channel d*16 + k: per plane, the 16 pixels
// of the block.
torch::Tensor SparseVolumeUnshuffleTorchOps(const torch::Tensor& sparse_depth_m, const DepthPlanes& planes) {
  auto [occupancy, residual] = SparseOccupancyResidual(sparse_depth_m, planes);
  const int64_t B = occupancy.size(0), D = occupancy.size(1);
  const int64_t h = occupancy.size(2) / 4, w = occupancy.size(3) / 4;
  auto per_plane = [&](const torch::Tensor& v) {
    return torch::pixel_unshuffle(v, 4).view({B, D, 16, h, w}).permute({0, 2, 1, 3, 4});
  };
  return torch::cat({per_plane(occupancy), per_plane(residual)}, 1);  // B x 32 x D x h x w
}

}  // namespace

// ---- The op.

torch::Tensor SparseVolumeUnshuffle(const torch::Tensor& sparse_depth_m, const DepthPlanes& planes) {
  const KernelPath path = PathWhere(KernelFits(sparse_depth_m) && !sparse_depth_m.requires_grad());
  if (path == KernelPath::kTorchOps) return SparseVolumeUnshuffleTorchOps(sparse_depth_m, planes);
  return SparseVolumeUnshuffleCpu(sparse_depth_m, planes, path);
}

}  // namespace kernels
}  // namespace rayfusion
