// CPU kernels for the per-pixel steps of a frame at full resolution, where LibTorch runs a chain of
// elementwise ops, each one pass over the image (and single-channel ones on one core): the sparse part of
// the cost volume, the plane softmax and expected depth of DepthRegression, NLSPN's affinities (TGASS,
// with a backward kernel that kernel_autograd.h wraps) and the support window's bounds. Plain CPU float
// tensors; the callers keep the torch ops for other devices and the tracer, and tests check that both
// agree.
#pragma once

#include <torch/torch.h>

namespace rayfusion {

// DepthRegression's head at inference, from its 3 x 3 x 3 conv run as one 3 x 3 conv2d over the D planes
// whose 48 output channels are the conv's three depth taps of the 16 logits (`plane_taps`, B D x 48 x h x
// w, plane-major as PlaneView, float or bf16, any layout, read channels-last; block j = depth index j of
// the kernel):
// logits(d) = taps(d - 1)[0:16] + taps(d)[16:32] + taps(d + 1)[32:48], zero past the first and last
// plane, the 16 logits the 4 x 4 sub-pixels of each quarter-resolution pixel as ShufflePlaneLogits reads
// them. Returns the softmax over the D planes per full-resolution pixel (B x D x 4h x 4w) and its
// expected depth (B x 1 x 4h x 4w) over plane_depths_m (D), in one pass instead of a transpose, a pixel
// shuffle, the softmax and a weighted sum; also max_i P(i) (B x 1 x 4h x 4w: the reciprocal of the
// softmax's sum, free here). The conv2d skips the NCDHW copy the 3D conv needs (384 x 512: 28 -> 14 ms).
struct PlaneSoftmax {
  torch::Tensor probabilities, depth_m, max_probability;
};
PlaneSoftmax PlaneSoftmaxCpu(const torch::Tensor& plane_taps, int64_t batch, const torch::Tensor& plane_depths_m);

// The cost volume's sparse part (SparseVolumeQuarter, cost_volume_builder.h, "unshuffle"): from the sparse
// depth (B x 1 x H x W, H and W multiples of 4, 0 = no sample) the B x 32 x D x H/4 x W/4 volume whose
// channel k < 16 is the occupancy of sub-pixel k = 4 row + col of each 4 x 4 block on the plane nearest to
// its sample and channel 16 + k the sample's offset from that plane in plane steps (in [-0.5, 0.5]), all
// else 0: one write per sample instead of two full-resolution D-plane maps, their unshuffles and the
// concatenation. Planes at depth_min_m + i step_m, i < num_planes. ChannelsLast3d, the U-Net's layout.
torch::Tensor SparseVolumeUnshuffleCpu(const torch::Tensor& sparse_depth_m, double depth_min_m, double step_m,
                                       int64_t num_planes);

}  // namespace rayfusion
