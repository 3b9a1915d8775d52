// `rayfusion info`: the resolved config and the machine setup, as text or JSON.
#include <nlohmann/json.hpp>

#include <cmath>
#include <iostream>
#include <sstream>

#include "cli/command.h"
#include "cli/info_extensions.h"
#include "core/system_info.h"
#include "eval/tsdf_reconstruction.h"
#include "models/fused_conv.h"

namespace rayfusion::cli {

namespace {

nlohmann::json SystemJson(const SystemInfo& s) {
  return {{"rayfusion_version", s.project_version}, {"libtorch_version", s.torch_version},
          {"threads", s.intra_op_threads},          {"hardware_cores", s.hardware_cores},
          {"blas", s.blas_library},                 {"cuda_available", s.cuda_available},
          {"distributed_gloo", s.distributed_available}, {"build_type", s.build_type},
          {"bf16", s.bf16},  // system.precision=bf16: native | converted | no
          // Optional: conv + activation as one primitive at inference (models/fused_conv.h).
          {"fused_inference_convs", FusedConvAvailable() ? "yes (" + FusedConvLibrary() + ")"
                                                         : std::string("no (install libdnnl-dev and reconfigure)")},
          // Optional: TSDF reconstruction metrics (eval.reconstruction.*) need it.
          {"open3d", Open3DAvailable() ? "yes (" + Open3DVersion() + ")" : std::string("no")}};
}

// An option's bound as a user writes it: integers as integers, reals in their shortest form.
std::string RangeBoundText(double bound, bool integer) {
  if (integer) return std::to_string(static_cast<int64_t>(std::llround(bound)));
  std::ostringstream text;
  text << bound;  // shortest form: 0.5, 1e+12, 65535
  return text.str();
}

void PrintAllKeys(const Config& cfg) {
  for (const auto& [key, e] : cfg.Entries()) {
    std::cout << key << " (" << ConfigTypeName(e.type) << ")";
    const bool integer = e.type == ConfigType::kInt || e.type == ConfigType::kIntList;
    if (e.min_value || e.max_value)
      std::cout << " in [" << (e.min_value ? RangeBoundText(*e.min_value, integer) : "-inf") << ", "
                << (e.max_value ? RangeBoundText(*e.max_value, integer) : "inf") << "]";
    if (!e.choices.empty()) {
      std::cout << " one of {";
      for (size_t i = 0; i < e.choices.size(); ++i) std::cout << (i ? ", " : "") << e.choices[i];
      std::cout << "}";
    }
    std::cout << "\n    " << e.doc << "\n";
  }
}

}  // namespace

void AddInfoCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand("info", "Print the resolved config, the machine setup and the registries");
  auto options = std::make_shared<ConfigOptions>();
  auto json = std::make_shared<bool>(false);
  auto all_keys = std::make_shared<bool>(false);
  auto variants_markdown = std::make_shared<bool>(false);
  AddConfigOptions(cmd, options.get());
  cmd->add_flag("--json", *json, "print as JSON (keys: config, system, registries, model)");
  cmd->add_flag("--all-keys", *all_keys, "list every config key with its type, range and documentation");
  cmd->add_flag("--variants-markdown", *variants_markdown,
                "print the model registry's variants as the Markdown table of docs/architecture.md");
  cmd->callback([options, json, all_keys, variants_markdown]() {
    if (*variants_markdown) {
      std::cout << VariantsMarkdown();
      return;
    }
    const Config cfg = ResolveConfig(*options);
    if (*all_keys) {
      PrintAllKeys(cfg);
      return;
    }
    const SystemInfo sys = GetSystemInfo();
    nlohmann::json extra = InfoExtensions(cfg);
    if (*json) {
      nlohmann::json out = {{"config", nlohmann::json::parse(cfg.ToJson())}, {"system", SystemJson(sys)}};
      for (auto it = extra.begin(); it != extra.end(); ++it) out[it.key()] = it.value();
      std::cout << out.dump(2) << "\n";
      return;
    }
    std::cout << "# resolved config";
    for (const auto& f : cfg.Files()) std::cout << " <- " << f;
    std::cout << "\n" << cfg.ToYaml(false) << "\n# system\n";
    const nlohmann::json sj = SystemJson(sys);
    for (auto it = sj.begin(); it != sj.end(); ++it) std::cout << it.key() << ": " << it.value() << "\n";
    for (auto it = extra.begin(); it != extra.end(); ++it)
      std::cout << "\n# " << it.key() << "\n" << it.value().dump(2) << "\n";
  });
}

}  // namespace rayfusion::cli
