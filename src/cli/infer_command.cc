// `rayfusion infer`: completes the depth of a user's recording (the `folder` layout, or any registered
// dataset through --config) frame by frame, carrying the fused state, and writes per frame a 16-bit depth
// png at a stated scale, a colourised depth png, an error map where GT exists and optionally a .ply, and on
// request one video of the whole run (RGB | sparse input | completed depth, eval/depth_video.h).
// The model is a checkpoint (eager) or a `rayfusion export` file (--torchscript); both run the same loop.
#include <spdlog/spdlog.h>

#include <filesystem>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>

#include "cli/command.h"
#include "core/error.h"
#include "core/file_util.h"
#include "data/sequence_dataset.h"
#include "data/sparse_sampler.h"
#include "eval/depth_video.h"
#include "eval/depth_visualization.h"
#include "eval/sequence_evaluator.h"
#include "models/torchscript_export.h"

namespace rayfusion::cli {

namespace fs = std::filesystem;

namespace {

struct VideoOptions {
  std::string path;  // empty = no video
  double fps = 10.0;
};

// The frame loop and everything infer writes, whichever model runs (eager checkpoint or TorchScript).
void RunInfer(const Config& cfg, DepthVideoModelImpl& model, const std::string& split, const fs::path& out,
              const VideoOptions& video_options) {
  EnsureDirectory(out);
  cfg.Save((out / "config.yaml").string());
  const auto dataset = BuildDataset(cfg, ParseSplit(split));
  RAYFUSION_CHECK(dataset->TotalFrames() > 0, "no frames to complete under '", cfg.GetString("data.root"), "'");
  for (const auto& note : dataset->Notes()) spdlog::info("data: {}", note);
  const SparseSampler sampler(SparseSamplerOptions::FromConfig(cfg, true));
  EvaluationOptions eval_options = EvaluationOptions::FromConfig(cfg);
  const VisualizationOptions vis = VisualizationOptions::FromConfig(cfg);
  const int64_t total = dataset->TotalFrames();
  int64_t done = 0;
  // Opened before the first frame runs so that an unwritable path fails at once, not after a long inference.
  std::unique_ptr<DepthVideoWriter> video;
  if (!video_options.path.empty()) {
    const fs::path video_path(video_options.path);
    if (video_path.has_parent_path()) EnsureDirectory(video_path.parent_path());
    const cv::Size frame_size = dataset->LoadFrame(0, 0).rgb.size();
    video = std::make_unique<DepthVideoWriter>(video_options.path, frame_size, video_options.fps, vis);
  }
  FrameProgress progress(total);
  FrameCallback write = [&](const Frame& frame, const torch::Tensor& depth, const torch::Tensor&, const FrameResult& fr) {
    std::string stem = dataset->NumSequences() > 1 ? frame.sequence_id + "_" + frame.frame_id : frame.frame_id;
    std::replace(stem.begin(), stem.end(), '/', '_');
    const cv::Mat pred = DepthTensorToMat(depth);
    WriteDepthPng16((out / "depth" / (stem + ".png")).string(), pred, vis.depth_png_scale);
    const ColorRange range = vis.RangeFor(pred);
    WriteImageAtomic((out / "color" / (stem + ".png")).string(), ColorizeDepth(pred, range));
    if (!frame.gt_depth_m.empty()) {
      WriteImageAtomic((out / "error" / (stem + ".png")).string(),
                       ColorizeError(pred, frame.gt_depth_m, 0.1 * (range.max_m - range.min_m) + 1e-3));
    }
    if (vis.write_ply) WritePointCloudPly((out / "ply" / (stem + ".ply")).string(), pred, frame.rgb, frame.K, vis.ply_stride);
    if (video) video->Add(frame.rgb, frame.sparse_depth_m, pred);
    ++done;
    spdlog::debug("infer {}/{}: {} ({} sparse points{}) {:.2f} s", done, total, stem, fr.sparse_points,
                  fr.fused ? ", fused" : ", single-view", fr.time_s);
    if (const std::string line = progress.Tick(); !line.empty()) spdlog::info("infer: {}", line);
  };
  const EvaluationResult result = EvaluateModel(model, *dataset, sampler, eval_options, write);
  nlohmann::json summary = {{"frames", done},
                            {"depth_png", {{"folder", "depth"}, {"scale_per_metre", vis.depth_png_scale},
                                           {"meaning", "uint16 value / scale = depth in metres (z), 0 = none"}}},
                            {"time_per_frame_s", result.mean_time_s},
                            {"notes", result.notes}};
  if (video) {
    video->Close();
    summary["video"] = {{"path", video_options.path},
                        {"frames", video->frames()},
                        {"fps", video_options.fps},
                        {"size_px", {video->video_size().width, video->video_size().height}},
                        {"layout", "RGB | sparse input | completed depth, colour bar below"},
                        {"color_range_m", {video->range().min_m, video->range().max_m}},
                        {"color_range_from", video->range_source()}};
  }
  if (result.frames > 0) summary["metrics_against_gt"] = {{"mae_m", result.mean.mae}, {"rmse_m", result.mean.rmse}, {"frames", result.frames}};
  AtomicWriteFile(out / "summary.json", summary.dump(2) + "\n");
  std::cout << summary.dump(2) << "\n";
}

}  // namespace

void AddInferCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand("infer", "Complete the depth of a recording and write depth pngs (see README, 'Inference')");
  auto options = std::make_shared<ConfigOptions>();
  auto checkpoint = std::make_shared<std::string>();
  auto torchscript = std::make_shared<std::string>();
  auto input = std::make_shared<std::string>();
  auto output = std::make_shared<std::string>();
  auto split = std::make_shared<std::string>("test");
  auto video = std::make_shared<VideoOptions>();
  AddConfigOptions(cmd, options.get());
  cmd->add_option("--checkpoint", *checkpoint, "trained checkpoint (its embedded config is the base when --config is omitted)");
  cmd->add_option("--torchscript", *torchscript, "run a `rayfusion export` file instead of a checkpoint (frames must have "
                                                 "its size; its embedded config is the base when --config is omitted)");
  cmd->add_option("--input", *input, "a recording in the folder layout (K.txt, rgb/, sparse/, optional gt/, poses.txt); "
                                     "omit to read data.name / data.root of the config");
  cmd->add_option("-o,--output", *output, "folder for depth/, color/, error/, ply/ and summary.json")->required();
  cmd->add_option("--split", *split, "split of a registered dataset (without --input): train | val | test");
  cmd->add_option("--video", video->path,
                  "also write one video (mp4v) of all frames: RGB | sparse input | completed depth, colour range of "
                  "infer.color_range (percentile: the first frame's, then fixed)");
  cmd->add_option("--video-fps", video->fps, "frame rate of --video (default 10)")->check(CLI::PositiveNumber);
  cmd->callback([=]() {
    RAYFUSION_CHECK(checkpoint->empty() != torchscript->empty(),
                    "rayfusion infer: give exactly one of --checkpoint CKPT or --torchscript FILE");
    ConfigOptions resolved = *options;
    if (!input->empty()) {
      // The user's own recording: the folder reader and its own sparse depth (never sampled from GT).
      resolved.overrides.insert(resolved.overrides.begin(),
                                {"data.name=folder", "data.root=" + *input, "data.eval_sparse.policy=dataset"});
    }
    if (!torchscript->empty()) {
      const auto model = LoadTorchScriptModel(*torchscript);
      const Config cfg = ResolveConfigWithEmbedded(resolved, model->config_yaml(), *torchscript);
      const TorchScriptMetadata& m = model->metadata();
      spdlog::info("infer: {} ({}, {} x {} frames, {} planes in [{}, {}] m)", *torchscript, m.model_name, m.height_px,
                   m.width_px, m.num_planes, m.depth_min_m, m.depth_max_m);
      RunInfer(cfg, *model, *split, *output, *video);
    } else {
      const Config cfg = ResolveConfigWithCheckpoint(resolved, *checkpoint);
      DepthVideoModel model = LoadModelFromCheckpoint(cfg, *checkpoint);
      RunInfer(cfg, *model, *split, *output, *video);
    }
  });
}

}  // namespace rayfusion::cli
