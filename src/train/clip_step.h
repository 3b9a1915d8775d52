// The forward and backward passes of one optimiser step over a clip, as the trainer and
// `rayfusion bench --train-step` both run them: frame after frame the model carries its fused state, the
// paper's losses of all frames are summed, and gradients are accumulated into the parameters' .grad
// (the caller zeroes them, reduces them across ranks and steps the optimiser).
//
// How the clip's autograd graph is held (train.recompute), all giving the same gradients:
// - detach_state: the state enters the next frame detached, so no gradient crosses frames: each frame's
//   loss is back-propagated as soon as it is computed and its graph freed (memory of one frame).
// - recompute "frame" (state not detached): each frame runs without a graph and keeps only its inputs;
//   backward runs it again, with the graph, one frame at a time, newest first (memory of about one frame
//   for one more forward pass per frame).
// - recompute "none": the whole clip's graph is kept until one backward (memory grows with T).
#pragma once

#include <torch/torch.h>

#include <map>
#include <string>
#include <vector>

#include "models/depth_video_model.h"
#include "train/losses.h"
#include "train/step_diagnostics.h"
#include "train/train_options.h"

namespace rayfusion {

struct ClipStepResult {
  std::map<std::string, double> terms;        // loss terms summed over the frames ("total", "l1", "ce", ...)
  std::vector<std::map<std::string, double>> frame_terms;  // per frame
  std::vector<FrameDiagnostics> diagnostics;  // per frame, when asked for
  std::vector<bool> fused;                    // per frame: whether it received a state
  std::map<std::string, double> phase_ms;     // "forward" (the model), "loss", "backward" (recomputation
                                              // included), "diagnostics" (the loss terms read out, and the
                                              // per-frame diagnostics where asked)
};

// Runs the clip's frames (`frames[t]` with ground truth `gt_m[t]`, B x 1 x H x W metres, 0 = invalid) and
// back-propagates the summed loss. With `diagnose`, each frame's diagnostics (step_diagnostics.h) too.
ClipStepResult ForwardBackwardClip(DepthVideoModelImpl& model, RayFusionLossImpl& loss, const DepthPlanes& planes,
                                   const std::vector<StepInput>& frames, const std::vector<torch::Tensor>& gt_m,
                                   const ClipStepOptions& options, bool diagnose = false);

}  // namespace rayfusion
