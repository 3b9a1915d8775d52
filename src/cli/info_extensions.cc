#include "cli/info_extensions.h"

#include "core/config.h"

namespace rayfusion::cli {

nlohmann::json InfoExtensions(const Config& cfg) {
  nlohmann::json out = nlohmann::json::object();
  (void)cfg;
  return out;
}

}  // namespace rayfusion::cli
