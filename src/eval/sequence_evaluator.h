// Streams every evaluation sequence in order, frame by frame, carrying the fused state from frame to
// frame (online: frame t sees frames <= t only), and scores each frame against its ground truth. The
// same loop serves `rayfusion eval`, validation during training and the interpolation baselines.
#pragma once

#include <torch/torch.h>

#include <functional>
#include <string>
#include <vector>

#include "data/batch.h"
#include "data/frame.h"
#include "eval/depth_metrics.h"
#include "models/depth_video_model.h"
#include "models/sample_accumulation.h"

namespace rayfusion {

class Config;
class OptionBinder;
class SequenceDataset;
class SparseSampler;

struct EvaluationOptions {
  MetricOptions metric;
  int64_t max_frames_per_sequence = 0;  // 0 = all
  int64_t max_frames_total = 0;         // 0 = all (validation during training caps it)
  bool single_view = false;             // drop the state every frame (the paper's "S" rows)
  int64_t state_reset_every = 0;        // restart the fused state every N frames of a sequence (0 = never)
  bool coarse_output = false;           // score the regression D_t instead of the refined depth (eval.output)
  double max_pose_jump_m = 1.0;         // a larger camera jump from the previous frame runs single-view
  int64_t max_frame_pixels = int64_t{1} << 22;  // a larger frame is refused before the model allocates for it
  uint64_t seed = 0;                    // seeds the sparse sampling of evaluation frames
  std::vector<std::string> baselines;   // eval.baselines (declared; no command reads it today)
  // eval.* (the metric's too) and system.seed (core/option_binder.h).
  void Bind(OptionBinder& b);
};

struct FrameResult {
  std::string sequence_id;
  std::string frame_id;
  int64_t index = 0;
  DepthMetrics metrics;
  int64_t sparse_points = 0;
  bool fused = false;     // whether a previous state was fused into this frame
  double time_s = 0.0;    // model (or baseline) time for this frame
};

struct EvaluationResult {
  std::string method;               // model name, "<model> (single-view)", or baseline name
  DepthMetrics mean;                // per-image metrics averaged over images
  int64_t frames = 0;               // frames with valid GT that were scored
  std::vector<FrameResult> per_frame;
  double mean_time_s = 0.0;
  std::vector<DistanceBandMetrics> bands;  // eval.distance_bands_m, in order (empty without bands)
  std::vector<std::string> notes;   // e.g. frames that fell back to single-view, and why
};

// What a caller may do with each frame's prediction (write pngs, fuse a TSDF, ...).
using FrameCallback = std::function<void(const Frame& frame, const torch::Tensor& depth_m,
                                         const torch::Tensor& confidence, const FrameResult& result)>;

// Runs `model` (in eval mode, without gradients; restores its training flag after).
EvaluationResult EvaluateModel(DepthVideoModelImpl& model, const SequenceDataset& dataset,
                               const SparseSampler& sampler, const EvaluationOptions& options,
                               const FrameCallback& callback = nullptr);

// Runs an interpolation baseline ("nearest" | "ip_basic" | "neighbours") on the same frames. With `accumulation` on, on
// the samples a model with the same model.sample_accumulation.* would see (its own reprojection), so that
// the fused path is compared with nearest fill of the same points.
EvaluationResult EvaluateBaseline(const std::string& baseline, const SequenceDataset& dataset,
                                  const SparseSampler& sampler, const EvaluationOptions& options,
                                  double max_depth_m, const FrameCallback& callback = nullptr,
                                  const SampleAccumulationOptions& accumulation = {});

// The model's per-step input from a batch (same tensors, no copy). Here, above both the data and the
// model layer, so that neither depends on the other.
StepInput ToStepInput(const FrameBatch& batch);

// H x W CV_32F <-> 1 x 1 x H x W float tensor.
torch::Tensor DepthMatToTensor(const cv::Mat& depth_m);
cv::Mat DepthTensorToMat(const torch::Tensor& depth_m);

}  // namespace rayfusion
