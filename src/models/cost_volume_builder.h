// C, the cost volume of one frame (paper; CostDCNet without its sparse 3D encoder):
//   V_o, V_r  occupancy and residual of the sparse depth on the D planes at full resolution, brought to
//             1/4 by per-plane pixel-unshuffle (4x4 block -> 16 channels, 32 in all) or pooling (2),
//   V_i       multi-scale RGB(+sparse) features of a 2D residual encoder at 1/4, broadcast along D,
//   V_t     = UNet3d([V_o, V_r, V_i])  : B x C x D x H/4 x W/4.
#pragma once

#include <torch/torch.h>

#include <string>
#include <vector>

#include "geometry/depth_planes.h"
#include "models/rgbd_encoder.h"
#include "models/unet3d.h"

namespace rayfusion {

class Config;
class OptionBinder;

struct CostVolumeOptions {
  std::vector<int64_t> encoder_channels = {32, 64, 128};  // 2D stage widths at 1/1, 1/2, 1/4
  int64_t image_feature_channels = 16;                    // per encoder scale
  std::vector<int64_t> unet_channels = {32, 48, 72, 96};  // 3D U-Net feature maps per level
  int64_t out_channels = 32;                              // C
  std::string sparse_downsample = "unshuffle";            // unshuffle | pool
  int64_t encoder_blocks = 1;                             // residual blocks per encoder stage
  // Units of the sparse depth channel of the 2D encoder's input: metres, or normalized (divided by d_max).
  // Metres: under Adam a weight moves by about the learning rate whatever its gradient, so an input 10x
  // smaller is learnt from 10x slower; divided by d_max the sparse depth barely reached the output on real data.
  std::string encoder_depth_input = "metres";
  // One more volume channel holding each plane's depth d_i (in the encoder's depth units). Image features
  // are broadcast along the planes, and 3D convs are translation-equivariant along D: without it a feature
  // that carries the (2D-densified) sparse depth cannot say which plane it favours, except through what
  // the network learns from the zero padding at the ends of the ray (README "Real data").
  bool plane_depth_channel = false;
  // Windows (odd, pixels) of the sparse-fill channels the 2D encoder reads besides RGB and the sparse map:
  // per window, the mean sparse depth within it and whether it holds a sample (SparseFillChannels). At a
  // tenth of the walk's points, samples lie about 40 px apart, beyond the encoder's receptive field; these
  // channels bring the nearest samples to every pixel (the multi-scale pooling of KBNet-style VOID models).
  // Empty = off (the paper's encoder).
  std::vector<int64_t> encoder_sparse_fill_px;
  // A nearest-sample prior (none | nearest | neighbours): each pixel's nearest sample depth and its distance to it
  // (NearestSamplePrior) enter the 2D encoder beside RGB, and the U-Net as one more volume channel (the
  // prior depth as a tent over its two nearest planes) and one map (the distance). Far from every sample
  // (30 points a frame: 20-45 px) the paper's cost volume holds nothing, and a model trained at 300 points
  // answers worse than nearest fill there, biased near (docs/history/sparsity.md); the prior gives it nearest
  // fill's unbiased answer to correct. neighbours: the same channels with the neighbour fill's depth
  // (NeighbourSampleFill) instead of the nearest sample's. none = the paper's cost volume.
  std::string sparse_prior = "none";
  // model.cost_volume.* (core/option_binder.h).
  void Bind(OptionBinder& b);
  // Channels per plane of the downsampled sparse volume (32 for unshuffle, 2 for pool).
  int64_t SparseChannels() const { return sparse_downsample == "pool" ? 2 : 32; }
  // Channels the nearest-sample prior adds to the encoder's input and to the U-Net's (0 when off).
  int64_t PriorChannels() const { return sparse_prior == "none" ? 0 : 2; }
  // Channels of the 2D encoder's input: RGB, the sparse depth, two per sparse-fill window, the prior's.
  int64_t EncoderInputChannels() const {
    return 4 + 2 * static_cast<int64_t>(encoder_sparse_fill_px.size()) + PriorChannels();
  }
};

// Occupancy and residual of `sparse_depth_m` (B x 1 x H x W, 0 = none) on `planes`, at full resolution:
// returns {V_o, V_r}, each B x D x H x W. A sample falls on plane round((d - d_min)/step) clamped to
// [0, D-1] (plane 0 included, unlike CostDCNet); V_r = (d - d_i)/step clamped to [-0.5, 0.5].
std::pair<torch::Tensor, torch::Tensor> SparseOccupancyResidual(const torch::Tensor& sparse_depth_m,
                                                                const DepthPlanes& planes);

// Sparse-fill channels of `sparse_depth_m` (B x 1 x H x W, 0 = none): for each odd window k of
// `windows_px`, the mean of the samples within the k x k window around each pixel (0 where it holds none)
// and 1 where it holds one (else 0): B x 2*len(windows_px) x H x W, in the units of `sparse_depth_m`.
torch::Tensor SparseFillChannels(const torch::Tensor& sparse_depth_m, const std::vector<int64_t>& windows_px);

// The nearest-sample prior of `sparse_depth_m` (B x 1 x H x W, metres, 0 = none): B x 2 x H x W holding
// each pixel's nearest sample depth (metres) and its distance to it in units of kPriorDistanceUnitPx, capped
// at kPriorDistanceCap. A frame without samples: depth 0, distance at the cap. Not differentiable (an input).
constexpr double kPriorDistanceUnitPx = 32.0;
constexpr double kPriorDistanceCap = 4.0;
torch::Tensor NearestSamplePrior(const torch::Tensor& sparse_depth_m);

// The same B x 2 x H x W layout with an interpolated first channel: each pixel's depth by inverse squared
// distance weighting of its nearest sample and of the nearest samples of the 8 pixels at that sample's
// distance around it (an approximation of its Voronoi neighbours), each distinct sample once. On the walk's
// frames 150-199 at 30 random points a frame: 98.6 mm MAE against nearest fill's 112.4 (at 300 points 27.6
// against 36.2; docs/history/sparsity.md, fifth sitting). Not differentiable (an input).
torch::Tensor NeighbourSampleFill(const torch::Tensor& sparse_depth_m);

// NearestSamplePrior for fill "nearest", NeighbourSampleFill for "neighbours" (the prior's and the gate's
// choice); another name is an error.
torch::Tensor SampleFillPrior(const torch::Tensor& sparse_depth_m, const std::string& fill);

// The prior's depth (B x 1 x h x w, metres, 0 = none) as a tent over the planes: B x 1 x D x h x w, weight
// 1 - |i - c| on the two planes around c = (d - d_min) / step (clamped to the planes), 0 where d = 0.
torch::Tensor PlaneTent(const torch::Tensor& depth_m, const DepthPlanes& planes);

// V_o, V_r at 1/4 resolution: B x SparseChannels() x D x H/4 x W/4 (H, W multiples of 4). unshuffle:
// channel k of V_o (k < 16) is pixel (k / 4, k % 4) of the 4x4 block, then the same 16 for V_r; pool:
// max of V_o and mean of V_r over the block's occupied pixels.
torch::Tensor SparseVolumeQuarter(const torch::Tensor& sparse_depth_m, const DepthPlanes& planes,
                                  const std::string& mode);

class CostVolumeBuilderImpl : public torch::nn::Module {
 public:
  CostVolumeBuilderImpl(const CostVolumeOptions& options, const DepthPlanes& planes);
  // rgb B x 3 x H x W in [0, 1], sparse_depth_m B x 1 x H x W; H, W multiples of 4.
  torch::Tensor forward(const torch::Tensor& rgb, const torch::Tensor& sparse_depth_m);
  const CostVolumeOptions& options() const { return options_; }

 private:
  CostVolumeOptions options_;
  DepthPlanes planes_;
  RgbdEncoder encoder{nullptr};
  UNet3d unet{nullptr};
};
TORCH_MODULE(CostVolumeBuilder);

}  // namespace rayfusion
