// `rayfusion eval`: evaluates a checkpoint (or an interpolation baseline) on a split and writes metrics.json,
// per_frame.csv and, on request, maps of the first frames and 3D reconstruction metrics
// (eval/evaluation_run.h says what each file holds).
#include <iostream>
#include <memory>

#include "cli/command.h"
#include "core/error.h"
#include "eval/evaluation_run.h"

namespace rayfusion::cli {

void AddEvalCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand("eval", "Evaluate a checkpoint (or an interpolation baseline) on a dataset split");
  auto options = std::make_shared<ConfigOptions>();
  auto run = std::make_shared<EvaluationRunOptions>();
  auto checkpoint = std::make_shared<std::string>();
  auto single_view = std::make_shared<bool>(false);
  auto reconstruction = std::make_shared<bool>(false);
  AddConfigOptions(cmd, options.get());
  cmd->add_option("--checkpoint", *checkpoint, "checkpoint to evaluate (its embedded config is used when --config is omitted)");
  cmd->add_option("--baseline", run->baseline, "evaluate an interpolation baseline instead: nearest | ip_basic | neighbours");
  cmd->add_option("-o,--output", run->output_dir, "folder for metrics.json, per_frame.csv and images")->required();
  cmd->add_option("--split", run->split, "split to evaluate: train | val | test (default test)");
  cmd->add_flag("--single-view", *single_view, "drop the fused state every frame (the paper's single-view rows)");
  cmd->add_option("--save-images", run->save_images, "for the first N frames write depth / GT / error pngs and float32 .npy maps (metres) into OUTPUT/images");
  cmd->add_flag("--reconstruction", *reconstruction,
                "also fuse TSDF meshes of the completed and the GT depth and report 3D metrics "
                "(= eval.reconstruction.enabled=true; needs a build with Open3D)");
  cmd->callback([=]() {
    RAYFUSION_CHECK(checkpoint->empty() != run->baseline.empty(),
                    "rayfusion eval: give exactly one of --checkpoint CKPT or --baseline NAME");
    Config cfg = ResolveConfigWithCheckpoint(*options, *checkpoint);
    if (*single_view) cfg.Set("eval.single_view", true, "--single-view");
    if (*reconstruction) cfg.Set("eval.reconstruction.enabled", true, "--reconstruction");
    EvaluationRunOptions method = *run;
    if (!checkpoint->empty())
      method.load_model = [path = *checkpoint](const Config& c) { return LoadModelFromCheckpoint(c, path); };
    const MetricsRecord record = RunEvaluation(cfg, method);
    std::cout << MetricsRecordToJson(record, MetricsLayout::kEvaluation).dump(2) << "\n";
  });
}

}  // namespace rayfusion::cli
