// The model registry: every DepthVideoModel by name (model.name). Entries are added explicitly inside
// ModelRegistry(), so the static-library linker cannot drop them.
#pragma once

#include "core/registry.h"
#include "models/depth_video_model.h"

namespace rayfusion {

class Config;

// rayfusion, rayfusion_no_spn, rayfusion_single_view, rayfusion_no_fusion, rayfusion_convgru.
const Registry<DepthVideoModel>& ModelRegistry();

// ModelRegistry().Build(cfg.GetString("model.name"), cfg).
DepthVideoModel BuildModel(const Config& cfg);

// The paper's parameter total of a registered variant (for budget checks), in parameters.
int64_t PaperParameterCount(const std::string& name);

}  // namespace rayfusion
