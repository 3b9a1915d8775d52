// Sample accumulation (not in the paper): the fused path's sparse input S_t is the frame's own samples plus
// the previous frames' samples, reprojected into frame t with the poses. The fused volume carries what the
// previous frames saw only at 1/4 resolution and through learnt weights; the samples themselves are exact
// 3D points. At a tenth of the walk's points (30 a frame, 40 px apart) a frame's own samples leave most
// pixels far from any sample, while ten frames' samples are as dense as 300 (docs/history/sparsity.md).
//
// The carried map is B x 2 x H x W: channel 0 the sample depth in metres in the current camera (0 = none),
// channel 1 its age in frames (0 = this frame's own). Reprojection splats every carried sample to its
// nearest pixel with a z-buffer (the nearest point wins a pixel); the frame's own samples overwrite
// reprojected ones; samples older than max_age_frames, behind the camera, outside the image or outside
// [d_min, d_max] are dropped. Background samples that the current view hides behind a foreground surface
// are not detected (no surface is known between samples): keep max_age_frames to the frames over which the
// camera moves little.
#pragma once

#include <torch/torch.h>

namespace rayfusion {

class OptionBinder;

struct SampleAccumulationOptions {
  int64_t max_age_frames = 0;  // frames a sample is carried (0 = off: the paper's per-frame sparse input)
  // model.sample_accumulation.* (core/option_binder.h).
  void Bind(OptionBinder& b);
  bool enabled() const { return max_age_frames > 0; }
};

// The carried map of a frame with only its own samples: sparse_depth_m B x 1 x H x W -> B x 2 x H x W.
torch::Tensor OwnSamples(const torch::Tensor& sparse_depth_m);

// samples: B x 2 x H x W living in camera previous_cam_to_world (B x 4 x 4, metres); K: B x 3 x 3 at H x W
// (the same camera for both frames). Returns the samples seen from current_cam_to_world, each one frame
// older, those older than max_age_frames or outside [depth_min_m, depth_max_m] dropped.
torch::Tensor ReprojectSamples(const torch::Tensor& samples, const torch::Tensor& previous_cam_to_world,
                               const torch::Tensor& current_cam_to_world, const torch::Tensor& K,
                               int64_t max_age_frames, double depth_min_m, double depth_max_m);

// The frame's own samples (B x 1 x H x W, 0 = none) over the reprojected ones (B x 2 x H x W).
torch::Tensor MergeSamples(const torch::Tensor& sparse_depth_m, const torch::Tensor& reprojected);

// One step of the accumulation, what the model and the baselines both run: this frame's carried map, its own
// samples (sparse_depth_m, B x 1 x H x W) over `previous` (B x 2 x H x W in previous_cam_to_world) reprojected
// into cam_to_world. `previous` undefined: its own samples only; `previous_valid` (B, bool; undefined = all)
// false for a sample: its carried samples are dropped.
torch::Tensor CarrySamples(const torch::Tensor& previous, const torch::Tensor& previous_cam_to_world,
                           const torch::Tensor& previous_valid, const torch::Tensor& sparse_depth_m,
                           const torch::Tensor& cam_to_world, const torch::Tensor& K,
                           const SampleAccumulationOptions& options, double depth_min_m, double depth_max_m);

}  // namespace rayfusion
