// TorchScript export of the per-frame step, traced in C++, and a DepthVideoModel that runs such a file.
//
// The file's `forward` is the step for one input size and batch:
//   forward(rgb, sparse_depth_m, K, cam_to_world, state_volume, state_cam_to_world, state_valid)
//     -> (depth_m, confidence, state_volume, state_cam_to_world, state_valid)
// with the conventions of StepInput (depth_video_model.h). The first frame passes `initial_state()`
// (a zero volume, identity pose, valid = false): the model treats valid = false exactly as "no previous
// frame" (ray_fusion_stage.h: rays without a valid previous voxel skip cross-attention), so one traced graph
// serves every frame. Variants without fusion (rayfusion_no_fusion, rayfusion_single_view) keep the same
// signature: they ignore the state inputs and still return a state, so callers need not tell them apart.
// A model with sample accumulation (model.sample_accumulation.*) carries its samples too: one more input
// and output, state_samples (B x 2 x H' x W', sample_accumulation.h), after state_valid.
// Sizes are constants of the trace; the input size, planes, units and state shapes are stored in the
// file's extra file "rayfusion.json" (kMetadataFile) and the resolved config in "config.yaml".
#pragma once

#include <torch/script.h>
#include <torch/torch.h>

#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "models/depth_video_model.h"

namespace rayfusion {

class RayFusionModelImpl;

inline constexpr const char* kTorchScriptMetadataFile = "rayfusion.json";
inline constexpr const char* kTorchScriptConfigFile = "config.yaml";

struct TorchScriptExportOptions {
  int64_t height_px = 0;   // input height H, pixels (> 0; a multiple of 4 when model.pad_mode = error)
  int64_t width_px = 0;    // input width W, pixels
  int64_t batch_size = 1;  // frames per call B
};

// What "rayfusion.json" holds (and what a loader needs to feed the graph).
struct TorchScriptMetadata {
  std::string model_name;
  int64_t height_px = 0;
  int64_t width_px = 0;
  int64_t batch_size = 1;
  int64_t num_planes = 0;
  double depth_min_m = 0.0;
  double depth_max_m = 0.0;
  std::vector<int64_t> state_volume_shape;  // B x C x D x ceil(H/4) x ceil(W/4)
  std::vector<int64_t> state_samples_shape; // B x 2 x H' x W' (padded size); empty: the model carries no samples
  std::string exported_at;                  // UTC, ISO 8601
  std::string ToJson() const;               // the full document, conventions included
  // Throws naming `source` when a field is missing or of the wrong type.
  static TorchScriptMetadata FromJson(const std::string& text, const std::string& source);
};

// Traces `model.Step` (eval mode, no gradients; the training flag is restored) at the given size on the
// model's device and returns a module with `forward` and `initial_state()`. The module's parameters and
// buffers are the model's own tensors, under the same names as its state dict.
torch::jit::Module TraceStep(RayFusionModelImpl& model, const TorchScriptExportOptions& options,
                             TorchScriptMetadata* metadata);

// TraceStep, then writes `path` atomically with the metadata and `config_yaml` as extra files.
// Returns the metadata written.
TorchScriptMetadata ExportTorchScript(RayFusionModelImpl& model, const TorchScriptExportOptions& options,
                                      const std::string& config_yaml, const std::filesystem::path& path);

// A loaded export behind the DepthVideoModel interface, so every frame loop (EvaluateModel, infer) runs
// it as it runs the eager model. Step fills depth_m, confidence and state; coarse_depth_m and
// probabilities are not exported (undefined). Inputs of another size or batch are refused naming the
// file and both sizes; an undefined state means initial_state().
class TorchScriptModelImpl : public DepthVideoModelImpl {
 public:
  // Throws naming `path` when it is missing, not TorchScript, or has no rayfusion metadata.
  explicit TorchScriptModelImpl(const std::string& path);
  StepOutput Step(const StepInput& input, const FusionState& previous) override;
  std::map<std::string, int64_t> ParameterCounts() const override;
  std::string Name() const override { return metadata_.model_name; }
  const TorchScriptMetadata& metadata() const { return metadata_; }
  const std::string& config_yaml() const { return config_yaml_; }
  const std::string& path() const { return path_; }
  torch::jit::Module& module() { return module_; }

 private:
  std::string path_;
  torch::jit::Module module_;
  TorchScriptMetadata metadata_;
  std::string config_yaml_;
};

std::shared_ptr<TorchScriptModelImpl> LoadTorchScriptModel(const std::string& path);

}  // namespace rayfusion
