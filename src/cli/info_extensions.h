// What the layers add to `rayfusion info`: the registries' contents and the model's parameter counts.
#pragma once

#include <nlohmann/json.hpp>

namespace rayfusion {
class Config;
namespace cli {

// {"registries": {"models": [...], "datasets": [...]}, "model": {...parameter counts...}}; each layer
// contributes once it exists.
nlohmann::json InfoExtensions(const Config& cfg);

}  // namespace cli
}  // namespace rayfusion
