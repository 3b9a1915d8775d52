#include "models/cost_volume_builder.h"

#include "core/config.h"
#include "core/error.h"
#include "core/option_binder.h"
#include "models/kernels/sparse_volume.h"
#include "models/volume_layout.h"

namespace rayfusion {

namespace F = torch::nn::functional;

void CostVolumeOptions::Bind(OptionBinder& b) {
  b.Ints("model.cost_volume.encoder_channels", &encoder_channels, "2D RGB-D encoder channels at 1/1, 1/2, 1/4 (CostDCNet: 64, 96, 128; 32 at full resolution for CPU speed)", 1, 4096);
  b.Int("model.cost_volume.image_feature_channels", &image_feature_channels, "channels each encoder scale contributes to the feature volume", 1, 4096);
  b.Ints("model.cost_volume.unet_channels", &unet_channels, "3D U-Net feature maps per level (CostDCNet f_maps 32, 48, 64, 80; sized to the paper's 1.03 M base)", 1, 4096);
  b.Int("model.cost_volume.out_channels", &out_channels, "C, channels of the cost volume (fusion works on C-channel tokens)", 1, 4096);
  b.Int("model.cost_volume.encoder_blocks", &encoder_blocks, "residual blocks per 2D encoder stage (CostDCNet-style ResNet: 1 here, 2 in a ResNet-18)", 1, 16);
  b.Choice("model.cost_volume.encoder_depth_input", &encoder_depth_input,
           "units of the sparse depth channel the 2D encoder reads beside RGB: metres, or normalized (divided by "
           "model.depth_max_m; learns real data far slower, README \"Real data\")",
           {"metres", "normalized"});
  b.Bool("model.cost_volume.plane_depth_channel", &plane_depth_channel,
         "add each plane's depth (encoder depth units) as one more channel of the U-Net's input volume, so "
         "broadcast image features can be compared with the plane they sit on");
  b.Choice("model.cost_volume.sparse_downsample", &sparse_downsample,
           "bringing full-resolution occupancy/residual to 1/4: unshuffle (4x4 block -> 16 channels) or pool",
           {"unshuffle", "pool"});
  b.Ints("model.cost_volume.encoder_sparse_fill_px", &encoder_sparse_fill_px,
         "odd windows (pixels) of sparse-fill channels for the 2D encoder: per window the mean sparse depth "
         "within it and whether it holds a sample (for very sparse input; empty = off, the paper's encoder)",
         1, 255);
  b.Choice("model.cost_volume.sparse_prior", &sparse_prior,
           "nearest-sample prior for very sparse input: none (the paper's cost volume), nearest (each pixel's "
           "nearest sample depth and distance enter the 2D encoder, and the U-Net as a tent over the planes) or "
           "neighbours (the same with the neighbour fill's depth)",
           {"none", "nearest", "neighbours"});
  for (const int64_t k : encoder_sparse_fill_px)
    RAYFUSION_CHECK(k % 2 == 1, "model.cost_volume.encoder_sparse_fill_px: windows must be odd (centred), got ", k);
  RAYFUSION_CHECK(encoder_channels.size() == 3, "model.cost_volume.encoder_channels: need 3 values (1/1, 1/2, 1/4), got ",
                  encoder_channels.size());
  RAYFUSION_CHECK(!unet_channels.empty(), "model.cost_volume.unet_channels: need at least one level");
}

std::pair<torch::Tensor, torch::Tensor> SparseOccupancyResidual(const torch::Tensor& sparse_depth_m,
                                                                const DepthPlanes& planes) {
  RAYFUSION_CHECK(sparse_depth_m.dim() == 4 && sparse_depth_m.size(1) == 1,
                  "sparse depth: expected B x 1 x H x W, got ", sparse_depth_m.sizes());
  const int64_t D = planes.size();
  const torch::Tensor valid = sparse_depth_m > 0;
  const torch::Tensor coordinate = (sparse_depth_m - planes.depth_min_m()) / planes.step_m();
  const torch::Tensor index = coordinate.round().clamp(0, static_cast<double>(D - 1));
  const torch::Tensor residual = (coordinate - index).clamp(-0.5, 0.5);
  const torch::Tensor plane_ids =
      torch::arange(D, sparse_depth_m.options()).view({1, D, 1, 1});
  const torch::Tensor occupancy = ((plane_ids == index) & valid).to(sparse_depth_m.scalar_type());
  return {occupancy, occupancy * residual};
}

namespace {

// Sums over the k x k window around each pixel (zeros outside), from an integral image: the same cost for
// every k (a 95 px window by pooling read 190 values a pixel). In float64, so that the differences of large
// running sums keep the float32 inputs' precision.
torch::Tensor BoxSums(const torch::Tensor& x, int64_t k) {
  const int64_t r = k / 2, H = x.size(2), W = x.size(3);
  // One more zero row and column in front: the integral image's "nothing above / left".
  const torch::Tensor integral =
      F::pad(x.to(torch::kFloat64), F::PadFuncOptions({r + 1, r, r + 1, r})).cumsum(2).cumsum(3);
  auto at = [&](int64_t row0, int64_t col0) { return integral.slice(2, row0, row0 + H).slice(3, col0, col0 + W); };
  return at(k, k) - at(0, k) - at(k, 0) + at(0, 0);
}

}  // namespace

torch::Tensor SparseFillChannels(const torch::Tensor& sparse_depth_m, const std::vector<int64_t>& windows_px) {
  RAYFUSION_CHECK(sparse_depth_m.dim() == 4 && sparse_depth_m.size(1) == 1,
                  "sparse depth: expected B x 1 x H x W, got ", sparse_depth_m.sizes());
  const torch::Tensor valid = (sparse_depth_m > 0).to(sparse_depth_m.scalar_type());
  const torch::Tensor both = torch::cat({sparse_depth_m * valid, valid}, 1);
  std::vector<torch::Tensor> channels;
  for (const int64_t k : windows_px) {
    RAYFUSION_CHECK(k >= 1 && k % 2 == 1, "sparse fill: windows must be odd, got ", k);
    const torch::Tensor box = BoxSums(both, k);
    const torch::Tensor sum_depth = box.narrow(1, 0, 1), count = box.narrow(1, 1, 1);
    const torch::Tensor has_sample = count > 0.5;  // counts are whole numbers
    channels.push_back(torch::where(has_sample, sum_depth / count.clamp_min(1.0), torch::zeros_like(sum_depth))
                           .to(sparse_depth_m.scalar_type()));
    channels.push_back(has_sample.to(sparse_depth_m.scalar_type()));
  }
  return torch::cat(channels, 1);
}

namespace {

// Each pixel's nearest sample by jump flooding (Rong & Tan 2006) in torch ops, so that it traces (TorchScript
// export) and runs on any device: each pixel keeps the nearest of the seeds its 8 neighbours at distance k
// hold, for k = the half size down to 1, and one more pass at k = 1 (JFA+1, which repairs almost every miss).
struct NearestSeeds {
  torch::Tensor depth;             // B x 1 x H x W float32, the sparse input
  torch::Tensor rows, cols;        // B x 1 x H x W, each pixel's own coordinates (float32)
  torch::Tensor index;             // B x 1 x H x W long, flat index y * W + x of the nearest sample
  torch::Tensor squared_distance;  // B x 1 x H x W, px^2 to it; >= kFar where the frame has no sample
  torch::Tensor found;             // B x 1 x H x W bool, false only in a frame without samples
};
constexpr double kFar = 1e9;  // the seed coordinate of "no seed yet": its distance dwarfs any real one

NearestSeeds FloodNearestSamples(const torch::Tensor& sparse_depth_m, const char* who) {
  RAYFUSION_CHECK(sparse_depth_m.dim() == 4 && sparse_depth_m.size(1) == 1, who,
                  ": expected B x 1 x H x W sparse depth, got ", sparse_depth_m.sizes());
  NearestSeeds s;
  s.depth = sparse_depth_m.detach().to(torch::kFloat32);
  const int64_t B = s.depth.size(0), H = s.depth.size(2), W = s.depth.size(3);
  const auto options = s.depth.options();
  s.rows = torch::arange(H, options).view({1, 1, H, 1}).expand({B, 1, H, W});
  s.cols = torch::arange(W, options).view({1, 1, 1, W}).expand({B, 1, H, W});
  const torch::Tensor is_sample = s.depth > 0;
  torch::Tensor seed = torch::cat({torch::where(is_sample, s.rows, torch::full_like(s.rows, kFar)),
                                   torch::where(is_sample, s.cols, torch::full_like(s.cols, kFar))}, 1);  // B x 2 x H x W
  auto squared_distance = [&](const torch::Tensor& c) {
    return (c.narrow(1, 0, 1) - s.rows).square() + (c.narrow(1, 1, 1) - s.cols).square();
  };
  torch::Tensor best = squared_distance(seed);
  std::vector<int64_t> steps;
  for (int64_t k = 1; k < std::max(H, W); k *= 2) steps.insert(steps.begin(), k);
  steps.push_back(1);
  for (const int64_t k : steps) {
    const torch::Tensor padded = F::pad(seed, F::PadFuncOptions({k, k, k, k}).value(kFar));
    for (const int64_t dy : {-k, int64_t{0}, k}) {
      for (const int64_t dx : {-k, int64_t{0}, k}) {
        if (dy == 0 && dx == 0) continue;
        const torch::Tensor candidate = padded.narrow(2, k + dy, H).narrow(3, k + dx, W);
        const torch::Tensor d = squared_distance(candidate);
        const torch::Tensor closer = d < best;
        seed = torch::where(closer, candidate, seed);
        best = torch::where(closer, d, best);
      }
    }
  }
  s.found = best < kFar;
  s.index = (seed.narrow(1, 0, 1) * static_cast<double>(W) + seed.narrow(1, 1, 1))
                .clamp(0, static_cast<double>(H * W - 1)).to(torch::kLong);
  s.squared_distance = best;
  return s;
}

// The distance channel of the prior: in kPriorDistanceUnitPx, capped (also where a frame has no sample).
torch::Tensor PriorDistance(const NearestSeeds& s) {
  return torch::where(s.found, s.squared_distance.sqrt() / kPriorDistanceUnitPx,
                      torch::full_like(s.squared_distance, kPriorDistanceCap)).clamp_max(kPriorDistanceCap);
}

// Per pixel: the depth of the sample at flat index `index` (B x K x H x W) of `depth` (B x 1 x H x W).
torch::Tensor DepthAt(const torch::Tensor& depth, const torch::Tensor& index) {
  return depth.flatten(1).gather(1, index.flatten(1)).view(index.sizes());
}

}  // namespace

torch::Tensor NearestSamplePrior(const torch::Tensor& sparse_depth_m) {
  const NearestSeeds s = FloodNearestSamples(sparse_depth_m, "nearest-sample prior");
  const torch::Tensor nearest_depth = DepthAt(s.depth, s.index);
  return torch::cat({torch::where(s.found, nearest_depth, torch::zeros_like(nearest_depth)), PriorDistance(s)}, 1);
}

torch::Tensor NeighbourSampleFill(const torch::Tensor& sparse_depth_m) {
  const NearestSeeds s = FloodNearestSamples(sparse_depth_m, "neighbour-sample fill");
  const int64_t H = s.depth.size(2), W = s.depth.size(3);
  // The candidates: the pixel's own nearest sample and those of the 8 pixels at its own nearest-sample
  // distance r around it, which are (nearly always) the samples whose Voronoi cells border its own.
  const torch::Tensor r = s.squared_distance.sqrt().round().clamp(1.0, static_cast<double>(std::max(H, W)));
  std::vector<torch::Tensor> candidates = {s.index};
  for (const int64_t dy : {-1, 0, 1}) {
    for (const int64_t dx : {-1, 0, 1}) {
      if (dy == 0 && dx == 0) continue;
      const torch::Tensor y = (s.rows + static_cast<double>(dy) * r).clamp(0, static_cast<double>(H - 1));
      const torch::Tensor x = (s.cols + static_cast<double>(dx) * r).clamp(0, static_cast<double>(W - 1));
      candidates.push_back(s.index.flatten(1).gather(1, (y * static_cast<double>(W) + x).to(torch::kLong).flatten(1))
                               .view(s.index.sizes()));
    }
  }
  // Inverse squared distance weights, each distinct sample once (a sample seen by several neighbours would
  // otherwise weigh several times), the distance floored at half a pixel so a sample's own pixel is finite.
  torch::Tensor weighted_sum = torch::zeros_like(s.depth), weight_sum = torch::zeros_like(s.depth);
  for (size_t a = 0; a < candidates.size(); ++a) {
    torch::Tensor repeated = torch::zeros_like(s.found);
    for (size_t b = 0; b < a; ++b) repeated = repeated.logical_or(candidates[a] == candidates[b]);
    const torch::Tensor row = torch::div(candidates[a], W, "floor").to(torch::kFloat32);
    const torch::Tensor col = torch::remainder(candidates[a], W).to(torch::kFloat32);
    const torch::Tensor squared = ((row - s.rows).square() + (col - s.cols).square()).clamp_min(0.25);
    const torch::Tensor weight = torch::where(repeated, torch::zeros_like(squared), squared.reciprocal());
    weighted_sum += weight * DepthAt(s.depth, candidates[a]);
    weight_sum += weight;
  }
  const torch::Tensor fill = weighted_sum / weight_sum.clamp_min(1e-12);
  return torch::cat({torch::where(s.found, fill, torch::zeros_like(fill)), PriorDistance(s)}, 1);
}

torch::Tensor SampleFillPrior(const torch::Tensor& sparse_depth_m, const std::string& fill) {
  if (fill == "nearest") return NearestSamplePrior(sparse_depth_m);
  if (fill == "neighbours") return NeighbourSampleFill(sparse_depth_m);
  Fail("sample fill: '", fill, "' is neither nearest nor neighbours");
}

torch::Tensor PlaneTent(const torch::Tensor& depth_m, const DepthPlanes& planes) {
  const int64_t D = planes.size();
  const torch::Tensor coordinate =
      ((depth_m - planes.depth_min_m()) / planes.step_m()).clamp(0, static_cast<double>(D - 1)).unsqueeze(2);
  const torch::Tensor plane_ids = torch::arange(D, depth_m.options()).view({1, 1, D, 1, 1});
  return (1.0 - (plane_ids - coordinate).abs()).clamp_min(0.0) * (depth_m > 0).to(depth_m.scalar_type()).unsqueeze(2);
}

torch::Tensor SparseVolumeQuarter(const torch::Tensor& sparse_depth_m, const DepthPlanes& planes,
                                  const std::string& mode) {
  RAYFUSION_CHECK(sparse_depth_m.size(2) % 4 == 0 && sparse_depth_m.size(3) % 4 == 0,
                  "sparse volume: H and W must be multiples of 4, got ", sparse_depth_m.size(2), " x ",
                  sparse_depth_m.size(3));
  // One op (kernels/sparse_volume.h): its kernel with or without gradients (the sparse depth is an input).
  if (mode == "unshuffle") return kernels::SparseVolumeUnshuffle(sparse_depth_m, planes);
  RAYFUSION_CHECK(mode == "pool", "model.cost_volume.sparse_downsample: unknown mode '", mode,
                  "'; known: unshuffle, pool");
  auto [occupancy, residual] = SparseOccupancyResidual(sparse_depth_m, planes);
  const torch::Tensor occ_max = F::max_pool2d(occupancy, F::MaxPool2dFuncOptions(4));
  const torch::Tensor count = F::avg_pool2d(occupancy, F::AvgPool2dFuncOptions(4)) * 16.0;
  const torch::Tensor res_mean = F::avg_pool2d(residual, F::AvgPool2dFuncOptions(4)) * 16.0 / count.clamp_min(1.0);
  return torch::stack({occ_max, res_mean}, 1);  // B x 2 x D x h x w
}

CostVolumeBuilderImpl::CostVolumeBuilderImpl(const CostVolumeOptions& options, const DepthPlanes& planes)
    : options_(options), planes_(planes) {
  encoder = register_module("encoder", RgbdEncoder(options.EncoderInputChannels(), options.encoder_channels, options.image_feature_channels,
                                                           options.encoder_blocks));
  unet = register_module("unet", UNet3d(options.SparseChannels() + encoder->out_channels() +
                                            (options.plane_depth_channel ? 1 : 0) +
                                            options.PriorChannels(),
                                        options.unet_channels, options.out_channels));
}

torch::Tensor CostVolumeBuilderImpl::forward(const torch::Tensor& rgb, const torch::Tensor& sparse_depth_m) {
  // The sparse depth enters the 2D encoder beside the RGB, in metres or divided by d_max (see the README's
  // real-data ablations for what each does).
  // Channels-last: LibTorch's 2D convs run about twice as fast on this machine in that layout.
  const double depth_scale = options_.encoder_depth_input == "metres" ? 1.0 : 1.0 / planes_.depth_max_m();
  std::vector<torch::Tensor> encoder_input = {rgb, sparse_depth_m * depth_scale};
  if (!options_.encoder_sparse_fill_px.empty()) {
    // The fill's depth channels in the encoder's depth units, its flags as they are.
    torch::Tensor fill = SparseFillChannels(sparse_depth_m, options_.encoder_sparse_fill_px);
    const int64_t K = fill.size(1) / 2;
    const torch::Tensor scale = torch::tensor({depth_scale, 1.0}, fill.options()).repeat({K}).view({1, 2 * K, 1, 1});
    encoder_input.push_back(fill * scale);
  }
  torch::Tensor prior;  // B x 2 x H x W: nearest sample depth (m), distance (kPriorDistanceUnitPx)
  if (options_.PriorChannels() > 0) {
    prior = SampleFillPrior(sparse_depth_m, options_.sparse_prior).to(sparse_depth_m.scalar_type());
    encoder_input.push_back(prior * torch::tensor({depth_scale, 1.0}, prior.options()).view({1, 2, 1, 1}));
  }
  const torch::Tensor image_features = encoder->forward(  // B x F x h x w
      torch::cat(encoder_input, 1).contiguous(at::MemoryFormat::ChannelsLast));
  const int64_t D = planes_.size();
  // V_i enters as a 4-D map, the same on every plane: the U-Net's first conv runs on it once rather than
  // on a broadcast volume (Pseudo3dConvImpl::ForwardBlocks).
  std::vector<torch::Tensor> parts = {SparseVolumeQuarter(sparse_depth_m, planes_, options_.sparse_downsample),
                                      image_features};
  if (prior.defined()) {
    // At 1/4 like the rest: the block's mean prior depth (0 only where the frame has no sample) and distance.
    const torch::Tensor quarter = F::avg_pool2d(prior, F::AvgPool2dFuncOptions(4));
    parts.push_back(PlaneTent(quarter.narrow(1, 0, 1), planes_));
    parts.push_back(quarter.narrow(1, 1, 1).contiguous());
  }
  if (options_.plane_depth_channel) {
    const torch::Tensor depths = planes_.DepthsTensor(image_features.options()) * depth_scale;  // D
    parts.push_back(depths.view({1, 1, D, 1, 1}).expand(
        {image_features.size(0), 1, D, image_features.size(2), image_features.size(3)}));
  }
  return unet->ForwardBlocks(std::move(parts));  // which frees them after its first conv
}

}  // namespace rayfusion
