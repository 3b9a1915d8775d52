// One video's frame-by-frame step, as every frame loop runs it (`rayfusion eval` and `infer` through
// EvaluateModel, and the streaming API, src/api/): the frame batched and moved to the model's device, the
// previous frame's fused state passed in unless this frame must run single-view, and the new state kept.
// One class, so that the API's values are the command line's by construction.
#pragma once

#include <torch/torch.h>

#include <string>

#include "data/frame.h"
#include "eval/sequence_evaluator.h"
#include "geometry/pose.h"
#include "models/depth_video_model.h"

namespace rayfusion {

struct SteppedFrame {
  StepOutput output;
  torch::Tensor depth_m;  // the depth eval.output names: output.depth_m (refined) or output.coarse_depth_m
  bool fused = false;     // whether the previous frame's state was fused into this one
  std::string note;       // why a frame with a previous state ran single-view ("" otherwise)
};

// The caller owns eval mode and the no-grad guard (EvaluateModel, the API). Uses eval.single_view,
// eval.state_reset_every, eval.max_pose_jump_m and eval.output of `options`.
class SequenceStepper {
 public:
  SequenceStepper(DepthVideoModelImpl& model, const EvaluationOptions& options);
  // `first`: the frame starts a sequence (the state is dropped before it runs).
  SteppedFrame Step(const Frame& frame, bool first);
  // Drops the state: the next frame runs single-view.
  void Reset();

 private:
  DepthVideoModelImpl& model_;
  EvaluationOptions options_;
  torch::Device device_;
  FusionState state_;
  Pose previous_pose_;
  bool previous_pose_valid_ = false;
  int64_t frames_since_reset_ = 0;
};

}  // namespace rayfusion
