// Names: RayFusion (ray_fusion_stage.h) is the fusion stage F; RayFusionModel (rayfusion_model.h) the whole network.
// The RayFusion model (Kim et al., ECCV 2024) as one online step:
//   V_t = C(I_t, S_t)  ->  V'_t = F(align(V'_{t-1}), V_t)  ->  D_t, P_t = R(V'_t)  ->  D'_t = H(D_t, P_t, I_t, S_t)
// and its ablation variants (model_registry.cc).
//
// Unpublished details chosen here (defaults in the option structs' initialisers, model.*), sized to the paper's
// parameter budget at D = 16 (counted by ParameterCounts(); rayfusion_model_test checks +-5 %):
//   C  2D encoder: conv3x3 4->32 + BN + ReLU, ResNet basic blocks 32 (1/1), 64 (1/2), 128 (1/4); a 1x1
//      head of 16 channels per scale after average pooling to 1/4 (48 channels broadcast along D).
//      CostDCNet uses 64/96/128; 32 at full resolution quarters the most expensive convs (CPU speed)
//      and the parameters go to the 1/4-resolution U-Net instead.
//      Sparse volume: per-plane pixel-unshuffle, 32 channels (16 occupancy + 16 residual).
//      3D U-Net: 80 -> f_maps (32, 48, 72, 96), two pseudo-3D convs per encoder and decoder level,
//      1x1x1 to C = 32.                                              ~1.02 M parameters
//   F  2 pseudo-3D convs per volume (separate weights for V_t and the aligned V'_{t-1}), sinusoidal
//      plane encoding, 4-head per-ray self-attention on each volume (separate weights), 4-head
//      cross-attention, post-norm LayerNorms, feed-forward 32 -> 128 -> 32 (ELU).    ~0.071 M
//   R  Conv3d 3x3x3, 32 -> 16, no bias (softmax ignores it).            ~0.014 M
//   H  NLSPN: conv3x3 6 -> 52 -> 52 -> 24 (ReLU; the last zero-initialised), gamma.  ~0.039 M
// Variants and the paper's totals: rayfusion C+F+R+H 1.15 M; rayfusion_no_spn C+F+R 1.11 M;
// rayfusion_no_fusion C+R 1.03 M (the ablation's base "A": its 1.03 M is 1.11 M minus the 0.08 M of
// fusion, so it has no SPN either); rayfusion_convgru C+ConvGRU+R 1.09 M (ablation row "A + ConvGRU",
// also without SPN); rayfusion_single_view: the full model's parameters, always self-attention only.
//
// Inputs whose H or W is not a multiple of 4: model.pad_mode = pad pads at the right/bottom (RGB
// replicated, sparse depth with zeros so no sample is duplicated; K stays valid) and crops the outputs;
// error throws naming the size.
#pragma once

#include <torch/torch.h>

#include <chrono>

#include <map>
#include <string>

#include "geometry/depth_planes.h"
#include "models/conv_gru_fusion.h"
#include "models/cost_volume_builder.h"
#include "models/depth_regression.h"
#include "models/depth_video_model.h"
#include "models/nearest_fill_gate.h"
#include "models/nlspn.h"
#include "models/ray_fusion_stage.h"
#include "models/sample_accumulation.h"

namespace rayfusion {

class Config;
class OptionBinder;

enum class FusionKind { kRay, kRaySingleView, kConvGru, kNone };

struct RayFusionModelOptions {
  std::string name = "rayfusion";
  double depth_min_m = 0.001;
  double depth_max_m = 10.0;
  int64_t num_planes = 16;
  std::string pad_mode = "pad";  // pad | error
  FusionKind fusion = FusionKind::kRay;
  bool use_spn = true;
  CostVolumeOptions cost_volume;
  RayFusionOptions ray_fusion;
  NLSPNOptions spn;
  SampleAccumulationOptions sample_accumulation;
  bool nearest_fill_gate = false;  // a learnt fall-back of D_t to nearest fill (nearest_fill_gate.h); off = the paper's R
  std::string nearest_fill_gate_fill = "nearest";  // nearest | neighbours: what the gate falls back to
  // model.* (core/option_binder.h): model.pad_mode, the planes (documented by geometry's DepthPlaneOptions)
  // and the stages' options; not the name, `fusion` and `use_spn`, which come from the variant.
  void Bind(OptionBinder& b);
  // model.* of `cfg` for the variant `name`.
  static RayFusionModelOptions FromConfig(const Config& cfg, const std::string& name, FusionKind fusion, bool use_spn);
};

class RayFusionModelImpl : public DepthVideoModelImpl {
 public:
  explicit RayFusionModelImpl(const RayFusionModelOptions& options);
  StepOutput Step(const StepInput& input, const FusionState& previous) override;
  std::map<std::string, int64_t> ParameterCounts() const override;
  std::string Name() const override { return options_.name; }
  const RayFusionModelOptions& options() const { return options_; }
  const DepthPlanes& planes() const { return planes_; }
  // Wall time of each stage of the last Step, in ms (cost_volume, alignment, fusion, regression,
  // refinement; a stage the variant lacks is absent); what the benchmark prints to show where a frame's
  // time goes.
  const std::map<std::string, double>& LastStageTimesMs() const { return last_stage_ms_; }

 private:
  // Throws naming the field unless `input` has consistent shapes, float dtypes and one device.
  void CheckInput(const StepInput& input) const;
  // Records the time since the previous lap (or the start of Step) as `stage`.
  void LapStage(const char* stage);
  // Whether this step uses `previous` (its volume and carried samples): a variant with fusion, not single-view.
  bool FusesPrevious(const FusionState& previous) const;
  torch::Tensor Fuse(torch::Tensor volume, const StepInput& input, const torch::Tensor& K_quarter,
                     const FusionState& previous);

  RayFusionModelOptions options_;
  DepthPlanes planes_;
  std::map<std::string, double> last_stage_ms_;
  std::chrono::steady_clock::time_point stage_clock_;
  CostVolumeBuilder cost_volume{nullptr};
  RayFusion fusion{nullptr};
  ConvGruFusion conv_gru{nullptr};
  DepthRegression regression{nullptr};
  NearestFillGate gate{nullptr};
  NLSPN spn{nullptr};
};

}  // namespace rayfusion
