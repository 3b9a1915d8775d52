// What `rayfusion eval` does, as one library call: streams every sequence of a split in order (the fused
// state carried frame to frame) and writes into the output folder
//   config.yaml                 the config it ran with
//   metrics.json, per_frame.csv the metrics record and one row per frame (eval/metrics_record.h)
//   images/                     for the first N frames: colour pngs and float32 .npy maps in metres
//                               (eval/eval_images.h)
//   meshes/                     with eval.reconstruction.enabled and .save_meshes: the TSDF meshes of the
//                               completed and of the GT depth (eval/tsdf_reconstruction.h, needs Open3D)
#pragma once

#include <functional>
#include <string>

#include "eval/metrics_record.h"
#include "eval/tsdf_reconstruction.h"
#include "models/depth_video_model.h"

namespace rayfusion {

class Config;
class OptionBinder;

// eval.reconstruction.* (core/option_binder.h): whether RunEvaluation fuses and scores TSDF meshes (needs a
// build with Open3D), whether it keeps them, and the fusion's settings.
struct ReconstructionOptions {
  bool enabled = false;
  bool save_meshes = true;
  TsdfOptions tsdf;  // validated only when enabled
  void Bind(OptionBinder& b);
};

struct EvaluationRunOptions {
  std::string output_dir;  // created when missing
  std::string split = "test";
  // The method: a model, built and loaded by `load_model` once the dataset has been found (so that an empty
  // split fails before a slow load), or, when load_model is empty, the interpolation baseline `baseline`.
  std::function<DepthVideoModel(const Config&)> load_model;
  std::string baseline;
  int save_images = 0;  // images/ for the first N frames
};

// Evaluates the method on the split of `cfg` (data.*, eval.*, eval.reconstruction.*, system.seed), writes
// the files above and returns the record written to metrics.json. Throws naming the problem when the split
// has no frames or reconstruction is asked of a build without Open3D.
MetricsRecord RunEvaluation(const Config& cfg, const EvaluationRunOptions& options);

}  // namespace rayfusion
