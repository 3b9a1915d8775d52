// One frame of an RGB-D video as every reader returns it, in metres and pixels (see
// ../shared/docs/datasets.md): RGB uint8 H x W x 3 (RGB order), sparse depth and ground truth as
// CV_32F metres with 0 = none / invalid, intrinsics K after any resize or crop, camera-to-world pose.
#pragma once

#include <opencv2/core.hpp>

#include <string>

#include "geometry/intrinsics.h"
#include "geometry/pose.h"

namespace rayfusion {

struct Frame {
  std::string sequence_id;   // e.g. ScanNet scene id, VOID sequence, KITTI drive + camera
  std::string frame_id;      // the dataset's own frame name (file stem)
  int64_t index = 0;         // position in the sequence (0-based, after frame_step)
  cv::Mat rgb;               // CV_8UC3, RGB order
  cv::Mat sparse_depth_m;    // CV_32F metres, 0 = no sample
  cv::Mat gt_depth_m;        // CV_32F metres, 0 = invalid; empty when the dataset has none
  Intrinsics K;              // pixels, at rgb's resolution
  Pose cam_to_world;         // metres
  bool has_pose = true;      // false where the dataset had no valid pose for this frame

  int height() const { return rgb.rows; }
  int width() const { return rgb.cols; }
};

}  // namespace rayfusion
