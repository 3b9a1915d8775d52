#include "cli/info_extensions.h"

#include "core/config.h"
#include "data/sequence_dataset.h"
#include "eval/interpolation_baselines.h"
#include "models/model_registry.h"

namespace rayfusion::cli {

nlohmann::json InfoExtensions(const Config& cfg) {
  nlohmann::json out = nlohmann::json::object();
  out["registries"]["models"] = ModelRegistry().Names();
  out["registries"]["datasets"] = DatasetRegistry().Names();
  out["registries"]["baselines"] = BaselineNames();
  // Building the model only allocates its (random) weights: cheap, and the counts are exact.
  const DepthVideoModel model = BuildModel(cfg);
  nlohmann::json parameters = nlohmann::json::object();
  for (const auto& [stage, count] : model->ParameterCounts()) parameters[stage] = count;
  out["model"] = {{"name", model->Name()}, {"parameters", parameters}};
  return out;
}

}  // namespace rayfusion::cli
