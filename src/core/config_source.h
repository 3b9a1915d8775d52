// Where a config value came from (ConfigEntry::source), for the sources code compares against: the merge
// that sets it (config.cc) and the checkpoint resolution that keeps command-line model keys
// (train/checkpoint_model.cc) must agree on the name.
#pragma once

namespace rayfusion {

inline constexpr char kCommandLineSource[] = "command line";

}  // namespace rayfusion
