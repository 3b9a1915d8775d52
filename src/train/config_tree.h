// The config tree moved to its own layer (config/config_tree.h). This include path stays for the fuzz
// harness (tests/fuzz/), which another branch is changing; include config/config_tree.h in new code.
#pragma once

#include "config/config_tree.h"
