// `rayfusion infer`: completes the depth of a user's recording (the `folder` layout, or any registered
// dataset through --config) frame by frame, carrying the fused state (eval/inference_run.h says what it
// writes). The model is a checkpoint (eager) or a `rayfusion export` file (--torchscript); both run the
// same loop.
#include <spdlog/spdlog.h>

#include <iostream>
#include <memory>

#include "cli/command.h"
#include "core/error.h"
#include "eval/inference_run.h"
#include "models/torchscript_export.h"

namespace rayfusion::cli {

namespace {

struct InferFlags {
  ConfigOptions config;
  std::string checkpoint, torchscript, input;
  InferenceRunOptions run;
};

}  // namespace

void AddInferCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand("infer", "Complete the depth of a recording and write depth pngs (see docs/evaluation.md)");
  auto f = std::make_shared<InferFlags>();
  AddConfigOptions(cmd, &f->config);
  cmd->add_option("--checkpoint", f->checkpoint, "trained checkpoint (its embedded config is the base when --config is omitted)");
  cmd->add_option("--torchscript", f->torchscript, "run a `rayfusion export` file instead of a checkpoint (frames must have "
                                                 "its size; its embedded config is the base when --config is omitted)");
  cmd->add_option("--input", f->input, "a recording in the folder layout (K.txt, rgb/, sparse/, optional gt/, poses.txt); "
                                     "omit to read data.name / data.root of the config");
  cmd->add_option("-o,--output", f->run.output_dir, "folder for depth/, color/, error/, ply/ and summary.json")->required();
  cmd->add_option("--split", f->run.split, "split of a registered dataset (without --input): train | val | test");
  cmd->add_option("--video", f->run.video_path,
                  "also write one video (mp4v) of all frames: RGB | sparse input | completed depth, colour range of "
                  "infer.color_range (percentile: the first frame's, then fixed)");
  cmd->add_flag("--npy", f->run.write_npy,
               "also write npy/<stem>.npy: the depth as float32 metres, unrounded (what the C++ API returns)");
  cmd->add_option("--video-fps", f->run.video_fps, "frame rate of --video (default 10)")->check(CLI::PositiveNumber);
  cmd->callback([f]() {
    RAYFUSION_CHECK(f->checkpoint.empty() != f->torchscript.empty(),
                    "rayfusion infer: give exactly one of --checkpoint CKPT or --torchscript FILE");
    ConfigOptions resolved = f->config;
    if (!f->input.empty()) {
      // The user's own recording: the folder reader and its own sparse depth (never sampled from GT).
      resolved.overrides.insert(resolved.overrides.begin(),
                                {"data.name=folder", "data.root=" + f->input, "data.eval_sparse.policy=dataset"});
    }
    if (!f->torchscript.empty()) {
      const auto model = LoadTorchScriptModel(f->torchscript);
      const Config cfg = ResolveConfigWithEmbedded(resolved, model->config_yaml(), f->torchscript);
      const TorchScriptMetadata& m = model->metadata();
      spdlog::info("infer: {} ({}, {} x {} frames, {} planes in [{}, {}] m)", f->torchscript, m.model_name, m.height_px,
                   m.width_px, m.num_planes, m.depth_min_m, m.depth_max_m);
      std::cout << RunInference(cfg, *model, f->run).dump(2) << "\n";
    } else {
      const Config cfg = ResolveConfigWithCheckpoint(resolved, f->checkpoint);
      DepthVideoModel model = LoadModelFromCheckpoint(cfg, f->checkpoint);
      std::cout << RunInference(cfg, *model, f->run).dump(2) << "\n";
    }
  });
}

}  // namespace rayfusion::cli
