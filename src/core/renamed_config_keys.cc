#include "core/renamed_config_keys.h"

namespace rayfusion {

const std::map<std::string, std::string>& RenamedConfigKeys() {
  // 2026-12-15: the TSDF metrics became eval.reconstruction.*, the Gloo options train.distributed.*.
  static const std::map<std::string, std::string> renamed = {
      {"eval.tsdf.enabled", "eval.reconstruction.enabled"},
      {"eval.tsdf.voxel_size_m", "eval.reconstruction.voxel_size_m"},
      {"eval.tsdf.truncation_m", "eval.reconstruction.truncation_m"},
      {"eval.tsdf.fscore_threshold_m", "eval.reconstruction.fscore_threshold_m"},
      {"train.dist.timeout_s", "train.distributed.timeout_s"},
  };
  return renamed;
}

const std::map<std::string, ConfigValue>& ValuesBeforeConfigKeysExisted() {
  // 2026-12-17: the gated cross-attention with the same-plane path became the default; checkpoints written
  // before model.fusion.gated existed have the post-norm cross-attention without that path.
  static const std::map<std::string, ConfigValue> before = {
      {"model.fusion.gated", false},
      {"model.fusion.previous_residual", false},
  };
  return before;
}

}  // namespace rayfusion
