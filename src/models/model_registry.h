// The model registry: every DepthVideoModel by name (model.name). Entries are added explicitly inside
// ModelRegistry(), so the static-library linker cannot drop them.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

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

// Declares the model layer's keys for the config tree (config/config_tree.h): ModelBuildOptions, the planes
// (geometry/depth_planes.h) and RayFusionModelOptions.
void DeclareModelOptions(OptionBinder& b);

// A registered variant as the docs and `rayfusion info` list it: one entry per variant, the only place its
// name, stages and parameter counts are written.
struct ModelVariant {
  std::string name;                // model.name
  std::string description;         // the registry's one line
  std::string paper_name;          // how the paper calls it ("" when it does not)
  std::string stages;              // "C + F + R + H" (docs/architecture.md: C, F, R, H)
  int64_t parameters = 0;          // the built model's total at the defaults (D = 16), exact
  int64_t paper_parameters = 0;    // the paper's rounded total
};

// The variants in registration order: rayfusion, rayfusion_no_spn, rayfusion_single_view,
// rayfusion_no_fusion, rayfusion_convgru.
const std::vector<ModelVariant>& ModelVariants();

// Every ModelVariants() entry by name, built from the config.
const Registry<DepthVideoModel>& ModelRegistry();

// ModelRegistry().Build(model.name, cfg), after applying system.cpu_training_kernels and system.precision.
DepthVideoModel BuildModel(const Config& cfg);

// The paper's parameter total of a registered variant (for budget checks), in parameters.
int64_t PaperParameterCount(const std::string& name);

}  // namespace rayfusion
