// What `rayfusion eval --save-images N` writes for each of its first N frames, in OUTPUT/images/, and what
// `rayfusion report` reads back for its figures. Per frame <stem> (sequence id _ frame id):
//   <stem>_depth_color.png, <stem>_gt_color.png,        colour maps for people (turbo; black = no value):
//   <stem>_error_color.png                              "_color" so that no "_depth.png" here is a picture
//                                                       while infer's depth/<stem>.png is metric uint16 depth
//   <stem>_rgb.png                                      the input colour image
//   <stem>_depth.npy, <stem>_gt.npy, <stem>_sparse.npy  the metric maps themselves, float32 metres (0 = none)
//   <stem>_confidence.npy                               the model's confidence in [0, 1] (models only)
#pragma once

#include <opencv2/core.hpp>

#include <filesystem>
#include <string>

#include "eval/depth_visualization.h"

namespace rayfusion {

struct EvalImageFrame {
  std::string stem;       // file name stem, no '/'
  cv::Mat rgb;            // CV_8UC3 in RGB order (as Frame holds it)
  cv::Mat pred_m;         // CV_32F metres
  cv::Mat gt_m;           // CV_32F metres, empty when the frame has no GT
  cv::Mat sparse_m;       // CV_32F metres, the sparse input the method saw (may be empty)
  cv::Mat confidence;     // CV_32F in [0, 1], empty for the interpolation baselines
};

// "<sequence>_<frame>" with '/' replaced, the stem every eval image of that frame shares.
std::string EvalImageStem(const std::string& sequence_id, const std::string& frame_id);

// Writes the files listed above into `dir` (created when missing).
void WriteEvalImages(const std::filesystem::path& dir, const EvalImageFrame& frame, const VisualizationOptions& vis);

}  // namespace rayfusion
