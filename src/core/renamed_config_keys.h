// Keys renamed since an earlier version, old name -> new name (renamed_config_keys.cc). Configs,
// overrides and the configs embedded in older checkpoints that use an old name still load: Config maps
// them to the new name with a warning.
#pragma once

#include <map>
#include <string>

#include "core/config.h"

namespace rayfusion {

const std::map<std::string, std::string>& RenamedConfigKeys();

// Keys added with a default that differs from how the code behaved before them -> that earlier behaviour.
// A config embedded in an older checkpoint does not name them and meant this value, not today's default
// (train/checkpoint_model.h applies it, so such checkpoints keep loading as the network they were).
const std::map<std::string, ConfigValue>& ValuesBeforeConfigKeysExisted();

}  // namespace rayfusion
