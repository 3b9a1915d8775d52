// Reference baselines that need no training, evaluated beside the model so every table has context:
//   nearest  - every pixel takes the depth of its nearest sparse sample (Euclidean, in pixels);
//   ip_basic - IP-Basic (Ku et al., CRV 2018) morphological filling on inverted depth, its "fast"
//              default pipeline; pixels it leaves empty (very sparse input) fall back to nearest;
//   neighbours - inverse squared distance blend of the samples of the pixel's Voronoi neighbours
//              (models' NeighbourSampleFill, the same fill the nearest-fill gate can fall back to).
#pragma once

#include <opencv2/core.hpp>

#include <string>
#include <vector>

namespace rayfusion {

// Sparse depth CV_32F metres (0 = none) -> dense CV_32F metres. An empty sparse map is an error.
cv::Mat NearestNeighborFill(const cv::Mat& sparse_m);
cv::Mat IpBasicFill(const cv::Mat& sparse_m, double max_depth_m);
cv::Mat NeighbourFill(const cv::Mat& sparse_m);

// Runs a baseline by name ("nearest" | "ip_basic" | "neighbours"); an unknown name lists the known ones.
cv::Mat RunBaseline(const std::string& name, const cv::Mat& sparse_m, double max_depth_m);
std::vector<std::string> BaselineNames();

}  // namespace rayfusion
