#include "eval/evaluation_run.h"

#include <spdlog/spdlog.h>

#include <filesystem>
#include <memory>

#include "core/config.h"
#include "core/error.h"
#include "core/file_util.h"
#include "core/option_binder.h"
#include "data/data_options.h"
#include "data/sequence_dataset.h"
#include "data/sparse_sampler.h"
#include "geometry/depth_planes.h"
#include "eval/depth_visualization.h"
#include "eval/eval_images.h"
#include "eval/interpolation_baselines.h"
#include "eval/sequence_evaluator.h"
#include "models/sample_accumulation.h"
#include "eval/tsdf_reconstruction.h"

namespace rayfusion {

namespace fs = std::filesystem;

namespace {

// What the frame loop does with each prediction besides scoring it: a progress line every 20 frames, the
// maps of the first `save_images` frames, and every frame into the TSDF volumes when reconstructing.
struct EvalFrameWriter {
  fs::path image_dir;
  int save_images = 0;
  bool has_confidence = false;  // a baseline's confidence is a constant 1 (it has none): not worth a map
  VisualizationOptions vis;
  SequenceReconstructions* reconstructions = nullptr;
  int64_t total = 0;
  int64_t seen = 0;
  int written = 0;

  void operator()(const Frame& frame, const torch::Tensor& depth, const torch::Tensor& confidence) {
    ++seen;
    if (seen % 20 == 0 || seen == total) spdlog::info("eval: {}/{} frames", seen, total);
    if (!reconstructions && written >= save_images) return;
    const cv::Mat pred = DepthTensorToMat(depth);
    if (reconstructions) reconstructions->AddFrame(frame, pred);
    if (written >= save_images) return;
    ++written;
    const bool with_confidence = has_confidence && confidence.defined();
    WriteEvalImages(image_dir,
                    {EvalImageStem(frame.sequence_id, frame.frame_id), frame.rgb, pred, frame.gt_depth_m,
                     frame.sparse_depth_m, with_confidence ? DepthTensorToMat(confidence) : cv::Mat()},
                    vis);
  }
};

}  // namespace

void ReconstructionOptions::Bind(OptionBinder& b) {
  // 3D reconstruction metrics (needs a build with Open3D): TSDF fusion of the completed and of the GT depth.
  b.Bool("eval.reconstruction.enabled", &enabled,
         "fuse each sequence's completed depth and its GT depth (frames with a valid pose only) into TSDF meshes and "
         "report accuracy / completeness / chamfer / precision / recall / F-score (needs a build with Open3D)");
  b.Bool("eval.reconstruction.save_meshes", &save_meshes, "write OUTPUT/meshes/<sequence>_pred.ply and <sequence>_gt.ply");
  tsdf.Bind(b);
}

MetricsRecord RunEvaluation(const Config& cfg, const EvaluationRunOptions& options) {
  const ReconstructionOptions reconstruction = ReadOptions<ReconstructionOptions>(cfg);
  const bool reconstruct = reconstruction.enabled;
  RAYFUSION_CHECK(!reconstruct || Open3DAvailable(), "eval.reconstruction.enabled: ", Open3DMissingMessage());
  if (reconstruct) reconstruction.tsdf.Validate("eval.reconstruction");
  const TsdfOptions tsdf_options = reconstruct ? reconstruction.tsdf : TsdfOptions{};
  const fs::path output(options.output_dir);
  EnsureDirectory(output);
  cfg.Save((output / "config.yaml").string());
  const auto dataset = BuildDataset(cfg, ParseSplit(options.split));
  RAYFUSION_CHECK(dataset->TotalFrames() > 0, "data.root '", ReadOptions<DataOptions>(cfg).root, "' has no frames in split '",
                  options.split, "'");
  for (const auto& note : dataset->Notes()) spdlog::info("data: {}", note);
  const SparseSampler sampler(SparseSamplerOptions::FromConfig(cfg, true));
  const EvaluationOptions eval_options = ReadOptions<EvaluationOptions>(cfg);
  EvalFrameWriter writer;
  writer.image_dir = output / "images";
  writer.save_images = options.save_images;
  writer.has_confidence = static_cast<bool>(options.load_model);
  writer.vis = ReadOptions<VisualizationOptions>(cfg);
  writer.total = dataset->TotalFrames();
  std::unique_ptr<SequenceReconstructions> reconstructions;
  if (reconstruct) {
    reconstructions = std::make_unique<SequenceReconstructions>(
        tsdf_options, reconstruction.save_meshes ? output / "meshes" : fs::path());
    writer.reconstructions = reconstructions.get();
  }
  const FrameCallback callback = [&writer](const Frame& frame, const torch::Tensor& depth,
                                           const torch::Tensor& confidence, const FrameResult&) {
    writer(frame, depth, confidence);
  };
  EvaluationResult result;
  if (options.load_model) {
    DepthVideoModel model = options.load_model(cfg);
    result = EvaluateModel(*model, *dataset, sampler, eval_options, callback);
  } else {
    result = EvaluateBaseline(options.baseline, *dataset, sampler, eval_options,
                              ReadOptions<DepthPlaneOptions>(cfg).depth_max_m, callback,
                              ReadOptions<SampleAccumulationOptions>(cfg));
  }
  MetricsRecord record = MakeMetricsRecord(result, eval_options.metric);
  record.data_notes = dataset->Notes();  // frames the reader left out, and why
  if (reconstructions) {
    const auto& sequences = reconstructions->Finish();
    for (const auto& seq : sequences)
      if (!seq.error.empty()) spdlog::warn("reconstruction: sequence '{}' not scored: {}", seq.sequence_id, seq.error);
    record.reconstruction = MakeReconstructionRecord(sequences, tsdf_options, output);
  }
  WriteMetricsRecord(output / "metrics.json", record);
  AtomicWriteFile(output / "per_frame.csv", PerFrameCsv(result.per_frame));
  return record;
}

}  // namespace rayfusion
