// The eval layer's options for the config tree (config/config_tree.h): eval.* and infer.*.
#pragma once

namespace rayfusion {

class OptionBinder;

// Declares eval.* and infer.*: EvaluationOptions (with the metric's keys), ReconstructionOptions (with the TSDF's)
// and VisualizationOptions. eval.weights binds with the checkpoint loader (train/checkpoint_model.h).
void DeclareEvalOptions(OptionBinder& b);

}  // namespace rayfusion
