// DepthRegression's head (depth_regression.h) as one op: the 3 x 3 x 3 conv of the fused volume to 16
// logits per voxel (the 4 x 4 sub-pixels of each quarter-resolution pixel, per plane), the softmax over the
// D planes per full-resolution pixel and its expected depth. The kernel path runs the conv as one conv2d
// over the planes whose 48 output channels are its three depth taps (skipping the NCDHW copy the 3D conv
// needs: 384 x 512, 28 -> 14 ms) and one pass instead of a transpose, a pixel shuffle, the softmax and a
// weighted sum.
#pragma once

#include <torch/torch.h>

#include "geometry/depth_planes.h"

namespace rayfusion {
namespace kernels {

// probabilities B x D x 4h x 4w, depth_m and max_probability (max_i P(i)) B x 1 x 4h x 4w, float32;
// max_probability only from the kernels (the reciprocal of the softmax's sum, free there), else undefined.
struct PlaneSoftmaxMaps {
  torch::Tensor probabilities, depth_m, max_probability;
};

// volume B x C x D x h x w; conv: its 3 x 3 x 3 Conv3d (16 x C x 3 x 3 x 3, no bias). Dispatch: the kernels
// for a CPU float32 or bf16 volume (bf16 inference: the taps stay bf16, read as they are) without
// gradients outside the tracer; the torch ops (the 3D conv, ShufflePlaneLogits, softmax, ExpectedDepth)
// otherwise.
PlaneSoftmaxMaps PlaneSoftmax(const torch::Tensor& volume, const torch::nn::Conv3d& conv, const DepthPlanes& planes);

namespace testing {

// The kernel alone on the conv2d's taps (B D x 48 x h x w, plane-major as PlaneView, float or bf16, any
// layout; block j = depth index j of the kernel): logits(d) = taps(d - 1)[0:16] + taps(d)[16:32] +
// taps(d + 1)[32:48], zero past the first and last plane. On the vector path, or the scalar one where
// ForceKernelPath says so.
PlaneSoftmaxMaps PlaneSoftmaxFromTaps(const torch::Tensor& plane_taps, int64_t batch, const torch::Tensor& plane_depths_m);

}  // namespace testing

}  // namespace kernels
}  // namespace rayfusion
