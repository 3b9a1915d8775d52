#include "config/config_tree.h"

#include "core/option_binder.h"
#include "core/system_info.h"
#include "data/data_options.h"
#include "eval/eval_options.h"
#include "models/model_registry.h"
#include "train/train_options.h"

namespace rayfusion {

namespace {

Config BuildDefaultConfig() {
  Config tree;
  OptionBinder b(&tree);
  // Owners before the structs that bind their keys without a doc (system.seed, model.depth_*, ...).
  DeclareOptions<SystemOptions>(b);
  DeclareDataOptions(b);
  DeclareModelOptions(b);
  DeclareTrainOptions(b);
  DeclareEvalOptions(b);
  return tree;
}

}  // namespace

Config DefaultConfig() {
  static const Config tree = BuildDefaultConfig();
  return tree;
}

Config LoadConfig(const std::string& config_file, const std::vector<std::string>& overrides) {
  return Config::Load(DefaultConfig(), config_file, overrides);
}

}  // namespace rayfusion
