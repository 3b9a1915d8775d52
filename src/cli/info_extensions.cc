#include "cli/info_extensions.h"

#include <cstdio>

#include "core/config.h"
#include "data/sequence_dataset.h"
#include "eval/interpolation_baselines.h"
#include "models/model_registry.h"

namespace rayfusion::cli {

namespace {

nlohmann::json VariantsJson() {
  nlohmann::json variants = nlohmann::json::array();
  for (const ModelVariant& v : ModelVariants())
    variants.push_back({{"name", v.name},
                        {"stages", v.stages},
                        {"parameters", v.parameters},
                        {"paper_parameters", v.paper_parameters},
                        {"description", v.description}});
  return variants;
}

// 1147353 -> "1,147,353".
std::string WithThousandsSeparators(int64_t n) {
  std::string digits = std::to_string(n), out;
  for (size_t i = 0; i < digits.size(); ++i) {
    if (i > 0 && (digits.size() - i) % 3 == 0) out += ',';
    out += digits[i];
  }
  return out;
}

// 1150000 -> "1.15 M".
std::string Millions(int64_t n) {
  char text[32];
  std::snprintf(text, sizeof(text), "%.2f M", static_cast<double>(n) * 1e-6);
  return text;
}

}  // namespace

nlohmann::json InfoExtensions(const Config& cfg) {
  nlohmann::json out = nlohmann::json::object();
  out["registries"]["models"] = ModelRegistry().Names();
  out["registries"]["datasets"] = DatasetRegistry().Names();
  out["registries"]["baselines"] = BaselineNames();
  out["variants"] = VariantsJson();
  // Building the model only allocates its (random) weights: cheap, and the counts are exact.
  const DepthVideoModel model = BuildModel(cfg);
  nlohmann::json parameters = nlohmann::json::object();
  for (const auto& [stage, count] : model->ParameterCounts()) parameters[stage] = count;
  out["model"] = {{"name", model->Name()}, {"parameters", parameters}};
  return out;
}

std::string VariantsMarkdown() {
  std::string table = "| variant | stages | parameters (D = 16) | paper |\n|---|---|---|---|\n";
  for (const ModelVariant& v : ModelVariants()) {
    const std::string name = "`" + v.name + "`" + (v.paper_name.empty() ? "" : " (" + v.paper_name + ")");
    table += "| " + name + " | " + v.stages + " | " + WithThousandsSeparators(v.parameters) + " | " +
             Millions(v.paper_parameters) + " |\n";
  }
  return table;
}

}  // namespace rayfusion::cli
