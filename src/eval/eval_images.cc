#include "eval/eval_images.h"

#include <opencv2/imgproc.hpp>

#include <algorithm>

#include "eval/npy_file.h"

namespace rayfusion {

std::string EvalImageStem(const std::string& sequence_id, const std::string& frame_id) {
  std::string stem = sequence_id + "_" + frame_id;
  std::replace(stem.begin(), stem.end(), '/', '_');
  return stem;
}

void WriteEvalImages(const std::filesystem::path& dir, const EvalImageFrame& f, const VisualizationOptions& vis) {
  auto file = [&](const char* suffix) { return (dir / (f.stem + suffix)).string(); };
  // The colour maps share one range, the GT's when there is GT, so that depth and GT pictures compare.
  const ColorRange range = vis.RangeFor(f.gt_m.empty() ? f.pred_m : f.gt_m);
  WriteImageAtomic(file("_depth_color.png"), ColorizeDepth(f.pred_m, range));
  WriteNpyFloat32(file("_depth.npy"), f.pred_m);
  if (!f.gt_m.empty()) {
    WriteImageAtomic(file("_gt_color.png"), ColorizeDepth(f.gt_m, range));
    WriteImageAtomic(file("_error_color.png"), ColorizeError(f.pred_m, f.gt_m, 0.1 * (range.max_m - range.min_m) + 1e-3));
    WriteNpyFloat32(file("_gt.npy"), f.gt_m);
  }
  if (!f.rgb.empty()) {
    cv::Mat bgr;
    cv::cvtColor(f.rgb, bgr, cv::COLOR_RGB2BGR);
    WriteImageAtomic(file("_rgb.png"), bgr);
  }
  if (!f.sparse_m.empty()) WriteNpyFloat32(file("_sparse.npy"), f.sparse_m);
  if (!f.confidence.empty()) WriteNpyFloat32(file("_confidence.npy"), f.confidence);
}

}  // namespace rayfusion
