#include "models/rayfusion_model.h"

#include <chrono>

#include "core/config.h"
#include "core/error.h"
#include "core/option_binder.h"
#include "models/volume_alignment.h"

namespace rayfusion {

namespace F = torch::nn::functional;
using torch::indexing::Slice;

void RayFusionModelOptions::Bind(OptionBinder& b) {
  b.Int("model.num_planes", &num_planes);  // geometry/depth_planes.h documents the planes
  b.Real("model.depth_min_m", &depth_min_m);
  b.Real("model.depth_max_m", &depth_max_m);
  b.Choice("model.pad_mode", &pad_mode, "inputs whose size is not a multiple of 4: pad (replicate, output cropped back) or error",
           {"pad", "error"});
  cost_volume.Bind(b);  // before ray_fusion, which reads its model.cost_volume.out_channels
  ray_fusion.Bind(b);
  spn.Bind(b);
  sample_accumulation.Bind(b);
  b.Bool("model.nearest_fill_gate", &nearest_fill_gate,
         "a learnt per-pixel fall-back of the regressed depth to the nearest sample's depth, before the refinement "
         "(false = the paper's regression)");
  b.Choice("model.nearest_fill_gate_fill", &nearest_fill_gate_fill,
           "what the gate falls back to: the nearest sample's depth, or the inverse-distance blend of the samples "
           "around the pixel (its Voronoi neighbours)",
           {"nearest", "neighbours"});
}

RayFusionModelOptions RayFusionModelOptions::FromConfig(const Config& cfg, const std::string& name,
                                                        FusionKind fusion, bool use_spn) {
  RayFusionModelOptions o = ReadOptions<RayFusionModelOptions>(cfg);
  o.name = name;
  o.fusion = fusion;
  o.use_spn = use_spn;
  return o;
}

RayFusionModelImpl::RayFusionModelImpl(const RayFusionModelOptions& options)
    : options_(options), planes_(options.depth_min_m, options.depth_max_m, options.num_planes) {
  cost_volume = register_module("cost_volume", CostVolumeBuilder(options.cost_volume, planes_));
  if (options.fusion == FusionKind::kRay || options.fusion == FusionKind::kRaySingleView) {
    fusion = register_module("fusion", RayFusion(options.ray_fusion));
  } else if (options.fusion == FusionKind::kConvGru) {
    conv_gru = register_module("fusion", ConvGruFusion(options.cost_volume.out_channels));
  }
  regression = register_module("regression", DepthRegression(options.cost_volume.out_channels, planes_));
  if (options.nearest_fill_gate) gate = register_module("nearest_fill_gate", NearestFillGate(planes_, options.nearest_fill_gate_fill));
  if (options.use_spn) spn = register_module("refinement", NLSPN(options.spn));
}

std::map<std::string, int64_t> RayFusionModelImpl::ParameterCounts() const {
  auto count = [](const torch::nn::Module* m) {
    int64_t n = 0;
    if (m)
      for (const auto& p : m->parameters()) n += p.numel();
    return n;
  };
  std::map<std::string, int64_t> counts;
  counts["cost_volume"] = count(cost_volume.get());
  counts["fusion"] = !fusion.is_empty() ? count(fusion.get()) : (!conv_gru.is_empty() ? count(conv_gru.get()) : 0);
  counts["regression"] = count(regression.get()) + (gate.is_empty() ? 0 : count(gate.get()));  // the gate adjusts D_t
  counts["refinement"] = spn.is_empty() ? 0 : count(spn.get());
  int64_t total = 0;
  for (const auto& p : parameters()) total += p.numel();
  counts["total"] = total;
  return counts;
}

void RayFusionModelImpl::CheckInput(const StepInput& in) const {
  auto check = [](const torch::Tensor& t, const char* name) {
    RAYFUSION_CHECK(t.defined(), "model input '", name, "' is undefined");
    RAYFUSION_CHECK(t.is_floating_point(), "model input '", name, "' must be floating point, got ", t.scalar_type());
  };
  check(in.rgb, "rgb");
  check(in.sparse_depth_m, "sparse_depth_m");
  check(in.K, "K");
  check(in.cam_to_world, "cam_to_world");
  RAYFUSION_CHECK(in.rgb.dim() == 4 && in.rgb.size(1) == 3, "model input 'rgb' must be B x 3 x H x W, got ", in.rgb.sizes());
  const int64_t B = in.rgb.size(0), H = in.rgb.size(2), W = in.rgb.size(3);
  RAYFUSION_CHECK(B > 0 && H >= 4 && W >= 4, "model input 'rgb': need B >= 1 and H, W >= 4, got ", in.rgb.sizes());
  RAYFUSION_CHECK(in.sparse_depth_m.dim() == 4 && in.sparse_depth_m.size(0) == B && in.sparse_depth_m.size(1) == 1 &&
                      in.sparse_depth_m.size(2) == H && in.sparse_depth_m.size(3) == W,
                  "model input 'sparse_depth_m' must be ", B, " x 1 x ", H, " x ", W, ", got ", in.sparse_depth_m.sizes());
  RAYFUSION_CHECK(in.K.dim() == 3 && in.K.size(0) == B && in.K.size(1) == 3 && in.K.size(2) == 3,
                  "model input 'K' must be ", B, " x 3 x 3, got ", in.K.sizes());
  RAYFUSION_CHECK(in.cam_to_world.dim() == 3 && in.cam_to_world.size(0) == B && in.cam_to_world.size(1) == 4 &&
                      in.cam_to_world.size(2) == 4,
                  "model input 'cam_to_world' must be ", B, " x 4 x 4, got ", in.cam_to_world.sizes());
  const auto device = in.rgb.device();
  for (const torch::Tensor* t : {&in.sparse_depth_m, &in.K, &in.cam_to_world})
    RAYFUSION_CHECK(t->device() == device, "model inputs live on different devices (", device, " and ", t->device(), ")");
}

torch::Tensor RayFusionModelImpl::Fuse(torch::Tensor volume, const StepInput& input,
                                       const torch::Tensor& K_quarter, const FusionState& previous) {
  if (options_.fusion == FusionKind::kNone) return volume;
  const bool use_previous = FusesPrevious(previous);
  torch::Tensor aligned, mask;
  if (use_previous) {
    RAYFUSION_CHECK(previous.volume.sizes() == volume.sizes(), "fusion state: volume ", previous.volume.sizes(),
                    " does not match this frame's ", volume.sizes(), " (same batch and image size needed)");
    RAYFUSION_CHECK(previous.cam_to_world.defined(), "fusion state: volume without cam_to_world");
    // Poses stay float32 (input.cam_to_world's) whatever the volume's type: bf16 inference keeps its
    // volumes bf16 (compute_precision.h).
    const AlignedVolume a = AlignVolume(previous.volume, previous.cam_to_world.to(input.cam_to_world.options()),
                                        input.cam_to_world, K_quarter, planes_);
    aligned = a.volume.to(volume.scalar_type());  // a state from an fp32 step fused into a bf16 one, or back
    mask = a.mask;
    if (previous.valid.defined()) {
      const torch::Tensor sample_valid = previous.valid.to(volume.device()).to(volume.scalar_type()).view({-1, 1, 1, 1, 1});
      mask = mask * sample_valid;
      aligned = aligned * sample_valid;
    }
    LapStage("alignment");
  }
  if (options_.fusion == FusionKind::kConvGru) return conv_gru->forward(volume, aligned);
  return fusion->forward(std::move(volume), std::move(aligned), mask);  // freed inside once used
}

bool RayFusionModelImpl::FusesPrevious(const FusionState& previous) const {
  return previous.defined() && options_.fusion != FusionKind::kNone && options_.fusion != FusionKind::kRaySingleView;
}

void RayFusionModelImpl::LapStage(const char* stage) {
  const auto now = std::chrono::steady_clock::now();
  last_stage_ms_[stage] = std::chrono::duration<double, std::milli>(now - stage_clock_).count();
  stage_clock_ = now;
}

StepOutput RayFusionModelImpl::Step(const StepInput& raw_input, const FusionState& previous) {
  CheckInput(raw_input);
  const int64_t H = raw_input.rgb.size(2), W = raw_input.rgb.size(3);
  const int64_t pad_h = (4 - H % 4) % 4, pad_w = (4 - W % 4) % 4;
  StepInput input = raw_input;
  if (pad_h || pad_w) {
    RAYFUSION_CHECK(options_.pad_mode == "pad", "model input of ", H, " x ", W,
                    " pixels: height and width must be multiples of 4 (model.pad_mode=error); use model.pad_mode=pad");
    // Right/bottom padding keeps pixel (u, v) where it was, so K stays valid.
    input.rgb = F::pad(raw_input.rgb, F::PadFuncOptions({0, pad_w, 0, pad_h}).mode(torch::kReplicate));
    input.sparse_depth_m = F::pad(raw_input.sparse_depth_m, F::PadFuncOptions({0, pad_w, 0, pad_h}));
  }
  const auto options = input.rgb.options();
  input.K = input.K.to(options);
  input.cam_to_world = input.cam_to_world.to(options);
  input.sparse_depth_m = input.sparse_depth_m.to(options);

  last_stage_ms_.clear();
  stage_clock_ = std::chrono::steady_clock::now();
  torch::Tensor samples;  // this frame's carried samples (sample accumulation only)
  if (options_.sample_accumulation.enabled()) {
    const bool carried = FusesPrevious(previous) && previous.samples.defined();
    samples = CarrySamples(carried ? previous.samples.to(options) : torch::Tensor(),
                           carried ? previous.cam_to_world.to(options) : torch::Tensor(), previous.valid,
                           input.sparse_depth_m, input.cam_to_world, input.K, options_.sample_accumulation,
                           planes_.depth_min_m(), planes_.depth_max_m());
    if (carried) input.sparse_depth_m = samples.index({Slice(), Slice(0, 1)}).contiguous();
  }
  torch::Tensor volume = cost_volume->forward(input.rgb, input.sparse_depth_m);
  LapStage("cost_volume");
  const torch::Tensor fused = Fuse(std::move(volume), input, QuarterIntrinsics(input.K), previous);
  if (options_.fusion != FusionKind::kNone) LapStage("fusion");
  const DepthRegressionImpl::Output regressed = regression->forward(fused);

  StepOutput out;
  out.coarse_depth_m = regressed.depth_m;
  out.probabilities = regressed.probabilities;
  out.confidence = options_.spn.confidence == "max_prob" && regressed.max_probability.defined()
                       ? regressed.max_probability
                       : PlaneConfidence(regressed.probabilities, regressed.depth_m, planes_, options_.spn.confidence);
  if (!gate.is_empty()) out.coarse_depth_m = gate->forward(regressed.depth_m, out.confidence, input.sparse_depth_m);
  LapStage("regression");
  out.depth_m = out.coarse_depth_m;
  if (!spn.is_empty()) {
    // Propagation with negative affinities extrapolates and, over many iterations, can drive a pixel far
    // outside the planes (even below 0 m): the refined depth is kept within [d_min, d_max].
    out.depth_m = spn->forward(out.coarse_depth_m, out.confidence, input.rgb, input.sparse_depth_m)
                      .clamp(planes_.depth_min_m(), planes_.depth_max_m());
    LapStage("refinement");
  }
  if (pad_h || pad_w) {
    auto crop = [&](const torch::Tensor& t) { return t.index({Slice(), Slice(), Slice(0, H), Slice(0, W)}); };
    out.depth_m = crop(out.depth_m);
    out.coarse_depth_m = crop(out.coarse_depth_m);
    out.probabilities = crop(out.probabilities);
    out.confidence = crop(out.confidence);
  }
  out.state.volume = fused;
  out.state.cam_to_world = input.cam_to_world;
  out.state.valid = torch::ones({input.rgb.size(0)}, options.dtype(torch::kBool));
  out.state.samples = samples;
  return out;
}

}  // namespace rayfusion
