// What the layers add to `rayfusion info`: the registries' contents, the model variants and the model's
// parameter counts.
#pragma once

#include <nlohmann/json.hpp>

#include <string>

namespace rayfusion {
class Config;
namespace cli {

// {"registries": {"models": [...], "datasets": [...]}, "variants": [...], "model": {...parameter counts...}};
// each layer contributes once it exists.
nlohmann::json InfoExtensions(const Config& cfg);

// The model registry's variants (models/model_registry.h ModelVariants) as a Markdown table: name, stages,
// parameters at D = 16 and the paper's total. docs/architecture.md holds this output between markers, and
// a test checks that the two agree (`rayfusion info --variants-markdown`).
std::string VariantsMarkdown();

}  // namespace cli
}  // namespace rayfusion
