// Keys renamed since an earlier version, old name -> new name (defined in config_defaults.cc). Configs,
// overrides and the configs embedded in older checkpoints that use an old name still load: Config maps
// them to the new name with a warning.
#pragma once

#include <map>
#include <string>

namespace rayfusion {

const std::map<std::string, std::string>& RenamedConfigKeys();

}  // namespace rayfusion
