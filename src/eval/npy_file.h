// 32-bit float maps as NumPy .npy files (format 1.0, little-endian '<f4', C order), so that Python tools
// (scripts/plot_report.py) read the metric depth, GT and confidence of an eval exactly, without the
// quantisation of a 16-bit png or the colour map of a picture.
#pragma once

#include <opencv2/core.hpp>

#include <filesystem>

namespace rayfusion {

// Writes an H x W CV_32F map as `path` (atomically).
void WriteNpyFloat32(const std::filesystem::path& path, const cv::Mat& map);

// Reads an H x W '<f4' .npy written by WriteNpyFloat32 (or numpy.save of a 2-D float32 C-order array).
// Throws naming the file when it is missing, truncated or holds another dtype, order or rank.
cv::Mat ReadNpyFloat32(const std::filesystem::path& path);

}  // namespace rayfusion
