// Frames stacked into tensors for the model: a FrameBatch is B frames of one time step, a ClipBatch the
// T time steps of B clips (what one training step consumes, frame by frame).
#pragma once

#include <torch/torch.h>

#include <string>
#include <vector>

#include "data/frame.h"

namespace rayfusion {

struct FrameBatch {
  torch::Tensor rgb;             // B x 3 x H x W float32, RGB in [0, 1]
  torch::Tensor sparse_depth_m;  // B x 1 x H x W float32 metres, 0 = no sample
  torch::Tensor gt_depth_m;      // B x 1 x H x W float32 metres, 0 = invalid; undefined when no frame has GT
  torch::Tensor K;               // B x 3 x 3 float32 pixels
  torch::Tensor cam_to_world;    // B x 4 x 4 float32 metres
  torch::Tensor pose_valid;      // B bool
  std::vector<std::string> sequence_ids;
  std::vector<std::string> frame_ids;
  std::vector<int64_t> frame_indices;

  int64_t size() const { return static_cast<int64_t>(sequence_ids.size()); }
  int64_t height() const { return rgb.size(2); }
  int64_t width() const { return rgb.size(3); }
};

// B clips x T steps, stored time-major: batch[t] holds frame t of every clip.
using ClipBatch = std::vector<FrameBatch>;

// Stacks frames of the same size. Throws rayfusion::Error naming both frames when sizes differ, and
// naming the frame on a wrong image type. Frames without GT get zeros (invalid) when others have it.
FrameBatch MakeFrameBatch(const std::vector<Frame>& frames);

// clips[b][t] -> ClipBatch (T FrameBatches of B). Every clip must have the same length.
ClipBatch MakeClipBatch(const std::vector<std::vector<Frame>>& clips);

// Moves every tensor to `device`.
FrameBatch ToDevice(const FrameBatch& batch, const torch::Device& device);

}  // namespace rayfusion
