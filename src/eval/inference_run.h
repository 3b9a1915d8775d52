// What `rayfusion infer` does, as one library call: completes the depth of every frame of a split (a user's
// recording in the `folder` layout, or any registered dataset) with the fused state carried frame to frame,
// and writes into the output folder
//   config.yaml       the config it ran with
//   depth/<stem>.png  uint16 depth, value / infer.depth_png_scale = metres (z), 0 = none
//   color/<stem>.png  colourised depth; error/<stem>.png where the frame has GT
//   ply/<stem>.ply    a coloured point cloud (infer.write_ply)
//   npy/<stem>.npy    the depth as float32 metres, exactly as computed (write_npy; NumPy's format)
//   summary.json      frames, the png convention, time per frame, notes, the video and, where GT exists,
//                     the metrics against it
// and, on request, one video of the whole run (RGB | sparse input | completed depth, eval/depth_video.h).
// <stem> is the frame id, prefixed by the sequence id when the split has several sequences.
#pragma once

#include <nlohmann/json.hpp>

#include <string>

#include "models/depth_video_model.h"

namespace rayfusion {

class Config;

struct InferenceRunOptions {
  std::string split = "test";
  std::string output_dir;   // created when missing
  std::string video_path;   // empty = no video
  double video_fps = 10.0;
  bool write_npy = false;   // npy/<stem>.npy: what the streaming API returns, bit for bit (no png rounding)
};

// Runs `model` (an eager model or a TorchScript export) over the split of `cfg`, writes the files above and
// returns what summary.json holds. The video is opened before the first frame runs, so that an unwritable
// path fails at once.
nlohmann::json RunInference(const Config& cfg, DepthVideoModelImpl& model, const InferenceRunOptions& options);

}  // namespace rayfusion
