#include "eval/eval_options.h"

#include "core/option_binder.h"
#include "eval/depth_visualization.h"
#include "eval/evaluation_run.h"
#include "eval/sequence_evaluator.h"

namespace rayfusion {

void DeclareEvalOptions(OptionBinder& b) {
  DeclareOptions<EvaluationOptions>(b);
  DeclareOptions<ReconstructionOptions>(b);
  DeclareOptions<VisualizationOptions>(b);
}

}  // namespace rayfusion
