// The interface every registered model implements: one online step per frame,
//   forward(frame inputs, previous state) -> (outputs, new state),
// the state being the fused cost volume plus the camera it lives in, so a video runs frame by frame
// and the step exports to TorchScript.
#pragma once

#include <torch/torch.h>

#include <map>
#include <string>

namespace rayfusion {

// One time step for a batch of B frames (all tensors on the model's device).
struct StepInput {
  torch::Tensor rgb;             // B x 3 x H x W, float32, RGB in [0, 1]
  torch::Tensor sparse_depth_m;  // B x 1 x H x W, float32 metres, 0 = no sample
  torch::Tensor K;               // B x 3 x 3, float32 pixels, at H x W
  torch::Tensor cam_to_world;    // B x 4 x 4, float32 metres
};

// What a step carries to the next frame. An undefined `volume` means "no previous frame": the model
// then runs single-view (self-attention only).
struct FusionState {
  torch::Tensor volume;        // B x C x D x H/4 x W/4: the fused volume V'_t (bf16 in bf16 inference)
  torch::Tensor cam_to_world;  // B x 4 x 4: the pose of the frame the volume lives in
  torch::Tensor valid;         // B, bool: per sample, whether `volume` may be fused (false: single-view)
  torch::Tensor samples;       // B x 2 x H x W: the accumulated sparse samples (sample_accumulation.h); undefined when off
  bool defined() const { return volume.defined(); }
};

struct StepOutput {
  torch::Tensor depth_m;          // B x 1 x H x W: the final depth (refined when the model has an SPN)
  torch::Tensor coarse_depth_m;   // B x 1 x H x W: D_t, the regression before refinement
  torch::Tensor probabilities;    // B x D x H x W: P_t, softmax over planes
  torch::Tensor confidence;       // B x 1 x H x W in [0, 1]
  FusionState state;              // carry into the next step
};

class DepthVideoModelImpl : public torch::nn::Module {
 public:
  ~DepthVideoModelImpl() override = default;
  // One online step. `previous` may be undefined (first frame).
  virtual StepOutput Step(const StepInput& input, const FusionState& previous) = 0;
  // Parameter counts per stage, in paper terms (e.g. "cost_volume", "fusion", "regression",
  // "refinement"), plus "total".
  virtual std::map<std::string, int64_t> ParameterCounts() const = 0;
  // The registry name this model was built as (e.g. "rayfusion_no_spn").
  virtual std::string Name() const = 0;
};

using DepthVideoModel = std::shared_ptr<DepthVideoModelImpl>;

// The device of a module's parameters; CPU for one without any (a loaded TorchScript file).
inline torch::Device ModuleDevice(const torch::nn::Module& module) {
  for (const auto& p : module.parameters()) return p.device();
  return torch::kCPU;
}

}  // namespace rayfusion
