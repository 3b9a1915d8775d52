// The config tree: every option of the project, declared by the options structs' bindings
// (core/option_binder.h) layer by layer, in pipeline order: system, data, synthetic, model, train, eval, infer.
// Its own layer: above the libraries that declare options (data, models, eval and train's options,
// train/train_options.h) and below the ones that load a run (train, bench, cli), so that core never calls
// up into the layers above it and the tests of a lower layer link the tree without the trainer.
//
// Adding an option: a field with its default in the options struct, and one line in the struct's Bind
// (key, field, doc with its unit, range or choices). A new struct: its Bind, and one DeclareOptions<T> line
// in its layer's Declare...Options (data/data_options.h, models/model_registry.h, eval/eval_options.h,
// train/train_options.h). `rayfusion info --all-keys` and a run's config.yaml list the tree.
#pragma once

#include <string>
#include <vector>

#include "core/config.h"

namespace rayfusion {

// The full tree of defaults (built once; returns a copy).
Config DefaultConfig();

// DefaultConfig(), then `config_file` (if not empty, with `_base_` inheritance), then `overrides`
// ("a.b=value").
Config LoadConfig(const std::string& config_file, const std::vector<std::string>& overrides = {});

}  // namespace rayfusion
