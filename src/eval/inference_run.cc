#include "eval/inference_run.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <filesystem>
#include <memory>

#include "core/config.h"
#include "core/error.h"
#include "core/file_util.h"
#include "core/option_binder.h"
#include "data/data_options.h"
#include "data/sequence_dataset.h"
#include "data/sparse_sampler.h"
#include "eval/depth_video.h"
#include "eval/depth_visualization.h"
#include "eval/metrics_record.h"
#include "eval/npy_file.h"
#include "eval/sequence_evaluator.h"

namespace rayfusion {

namespace fs = std::filesystem;

namespace {

// The files of one completed frame.
void WriteInferenceFrame(const fs::path& out, const std::string& stem, const Frame& frame, const cv::Mat& pred,
                         const VisualizationOptions& vis) {
  WriteDepthPng16((out / "depth" / (stem + ".png")).string(), pred, vis.depth_png_scale);
  const ColorRange range = vis.RangeFor(pred);
  WriteImageAtomic((out / "color" / (stem + ".png")).string(), ColorizeDepth(pred, range));
  if (!frame.gt_depth_m.empty()) {
    WriteImageAtomic((out / "error" / (stem + ".png")).string(),
                     ColorizeError(pred, frame.gt_depth_m, 0.1 * (range.max_m - range.min_m) + 1e-3));
  }
  if (vis.write_ply) WritePointCloudPly((out / "ply" / (stem + ".ply")).string(), pred, frame.rgb, frame.K, vis.ply_stride);
}

nlohmann::json VideoJson(const DepthVideoWriter& video, const InferenceRunOptions& options) {
  return {{"path", options.video_path},
          {"frames", video.frames()},
          {"fps", options.video_fps},
          {"size_px", {video.video_size().width, video.video_size().height}},
          {"layout", "RGB | sparse input | completed depth, colour bar below"},
          {"color_range_m", {video.range().min_m, video.range().max_m}},
          {"color_range_from", video.range_source()}};
}

}  // namespace

nlohmann::json RunInference(const Config& cfg, DepthVideoModelImpl& model, const InferenceRunOptions& options) {
  const fs::path out(options.output_dir);
  EnsureDirectory(out);
  if (options.write_npy) EnsureDirectory(out / "npy");
  cfg.Save((out / "config.yaml").string());
  const auto dataset = BuildDataset(cfg, ParseSplit(options.split));
  RAYFUSION_CHECK(dataset->TotalFrames() > 0, "no frames to complete under '", ReadOptions<DataOptions>(cfg).root, "'");
  for (const auto& note : dataset->Notes()) spdlog::info("data: {}", note);
  const SparseSampler sampler(SparseSamplerOptions::FromConfig(cfg, true));
  const EvaluationOptions eval_options = ReadOptions<EvaluationOptions>(cfg);
  const VisualizationOptions vis = ReadOptions<VisualizationOptions>(cfg);
  const int64_t total = dataset->TotalFrames();
  int64_t done = 0;
  std::unique_ptr<DepthVideoWriter> video;
  if (!options.video_path.empty()) {
    const fs::path video_path(options.video_path);
    if (video_path.has_parent_path()) EnsureDirectory(video_path.parent_path());
    const cv::Size frame_size = dataset->LoadFrame(0, 0).rgb.size();
    video = std::make_unique<DepthVideoWriter>(options.video_path, frame_size, options.video_fps, vis);
  }
  FrameProgress progress(total);
  FrameCallback write = [&](const Frame& frame, const torch::Tensor& depth, const torch::Tensor&, const FrameResult& fr) {
    std::string stem = dataset->NumSequences() > 1 ? frame.sequence_id + "_" + frame.frame_id : frame.frame_id;
    std::replace(stem.begin(), stem.end(), '/', '_');
    const cv::Mat pred = DepthTensorToMat(depth);
    WriteInferenceFrame(out, stem, frame, pred, vis);
    if (options.write_npy) WriteNpyFloat32(out / "npy" / (stem + ".npy"), pred);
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
    summary["video"] = VideoJson(*video, options);
  }
  if (result.frames > 0)
    summary["metrics_against_gt"] =
        MetricsRecordToJson(MakeMetricsRecord(result, eval_options.metric), MetricsLayout::kInference);
  AtomicWriteFile(out / "summary.json", summary.dump(2) + "\n");
  return summary;
}

}  // namespace rayfusion
