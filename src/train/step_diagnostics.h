// What a training step shows beyond its losses (the instrumented real-data runs of docs/history/real-data-ablations.md): per frame of the
// clip, how peaked the plane probabilities are, whether the refinement collapses depth to the bottom of
// the plane range or strays far from the regression; per stage, the gradient norm. Written to log.jsonl
// on every logged step, so a run that does not learn shows where it stalls.
#pragma once

#include <torch/torch.h>

#include <map>
#include <string>

#include "geometry/depth_planes.h"
#include "models/depth_video_model.h"

namespace rayfusion {

struct FrameDiagnostics {
  double plane_entropy = 0;          // mean over valid-GT pixels of -sum_i P_i log P_i (nats; uniform = log D)
  double coarse_mae_m = 0;           // |D_t - gt| over valid GT
  double refined_mae_m = 0;          // |D'_t - gt| over valid GT
  double floor_share = 0;            // share of pixels whose refined depth is within 1 mm of d_min (collapse)
  double far_from_coarse_share = 0;  // share of pixels whose refined depth is more than one plane step from D_t
};

// `out` of one Step (B x ... tensors), `gt_m` B x 1 x H x W (0 = invalid). No gradients are recorded.
FrameDiagnostics DiagnoseFrame(const StepOutput& out, const torch::Tensor& gt_m, const DepthPlanes& planes);

// L2 norm of the gradients of each direct child module (e.g. cost_volume, fusion, regression, refinement)
// after backward; children without gradients are left out.
std::map<std::string, double> GradientNormsPerStage(const torch::nn::Module& model);

}  // namespace rayfusion
