// The model registry: every DepthVideoModel by name (model.name). Entries are added explicitly inside
// ModelRegistry(), so the static-library linker cannot drop them.
#pragma once

#include <string>

#include "core/registry.h"
#include "models/depth_video_model.h"

namespace rayfusion {

class Config;
class OptionBinder;

// What BuildModel reads besides the variant's model.* (core/option_binder.h): model.name and the
// process-wide arithmetic, system.cpu_training_kernels (models/kernels/kernel_path.h) and system.precision
// (models/compute_precision.h).
struct ModelBuildOptions {
  std::string name = "rayfusion";
  bool cpu_training_kernels = true;
  std::string precision = "fp32";  // fp32 | bf16 | auto
  void Bind(OptionBinder& b);
};

// Declares the model layer's keys for the config tree (train/config_tree.h): ModelBuildOptions, the planes
// (geometry/depth_planes.h) and RayFusionModelOptions.
void DeclareModelOptions(OptionBinder& b);

// rayfusion, rayfusion_no_spn, rayfusion_single_view, rayfusion_no_fusion, rayfusion_convgru.
const Registry<DepthVideoModel>& ModelRegistry();

// ModelRegistry().Build(model.name, cfg), after applying system.cpu_training_kernels and system.precision.
DepthVideoModel BuildModel(const Config& cfg);

// The paper's parameter total of a registered variant (for budget checks), in parameters.
int64_t PaperParameterCount(const std::string& name);

}  // namespace rayfusion
