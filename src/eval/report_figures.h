// Figures of the demo report, drawn with OpenCV (no plotting package in Debian's C++ world):
// training curves from a run's log.jsonl, and side-by-side depth / error panels from eval image folders.
#pragma once

#include <string>
#include <vector>

namespace rayfusion {

// Plots training loss (left) and validation MAE (right) against the step from RUN/log.jsonl into
// `png_path`. Throws naming the file when the log is missing or has no records.
void PlotTrainingCurves(const std::string& log_jsonl_path, const std::string& png_path);

// For up to `max_frames` frames present in every folder (files <stem>_depth.png, <stem>_error.png and,
// in the first folder, <stem>_gt.png written by `rayfusion eval --save-images`), writes
// `output_dir/frame_<stem>.png`: top row GT then each folder's depth, bottom row each folder's error.
// Returns the files written.
std::vector<std::string> ComposeSideBySide(const std::vector<std::string>& image_dirs, const std::vector<std::string>& labels,
                                           const std::string& output_dir, int max_frames);

}  // namespace rayfusion
