#include "eval/interpolation_baselines.h"

#include <opencv2/imgproc.hpp>

#include "core/error.h"
#include "eval/sequence_evaluator.h"  // DepthMatToTensor, DepthTensorToMat
#include "models/cost_volume_builder.h"

namespace rayfusion {

namespace {

void CheckSparse(const cv::Mat& sparse_m, const char* who) {
  RAYFUSION_CHECK(!sparse_m.empty() && sparse_m.type() == CV_32F, who, ": sparse depth must be a CV_32F map in metres");
  RAYFUSION_CHECK(cv::countNonZero(sparse_m > 0) > 0, who, ": the sparse depth map has no samples");
}

cv::Mat Diamond(int size) {
  cv::Mat k = cv::Mat::zeros(size, size, CV_8U);
  const int r = size / 2;
  for (int y = 0; y < size; ++y)
    for (int x = 0; x < size; ++x)
      if (std::abs(x - r) + std::abs(y - r) <= r) k.at<uint8_t>(y, x) = 1;
  return k;
}

// Fills empty (0) pixels of `depth` with their grey dilation by `kernel` (valid values only).
void FillEmptyWithDilation(cv::Mat& depth, const cv::Mat& kernel) {
  cv::Mat dilated;
  cv::dilate(depth, dilated, kernel);
  dilated.copyTo(depth, depth <= 0);
}

}  // namespace

cv::Mat NearestNeighborFill(const cv::Mat& sparse_m) {
  CheckSparse(sparse_m, "nearest fill");
  // distanceTransform measures to the nearest zero pixel: make the samples the zeros.
  cv::Mat not_sample = sparse_m <= 0;
  cv::Mat distance, labels;
  cv::distanceTransform(not_sample, distance, labels, cv::DIST_L2, cv::DIST_MASK_5, cv::DIST_LABEL_PIXEL);
  double max_label = 0;
  cv::minMaxLoc(labels, nullptr, &max_label);
  std::vector<float> depth_of_label(static_cast<size_t>(max_label) + 1, 0.0f);
  for (int y = 0; y < sparse_m.rows; ++y)
    for (int x = 0; x < sparse_m.cols; ++x)
      if (sparse_m.at<float>(y, x) > 0) depth_of_label[labels.at<int>(y, x)] = sparse_m.at<float>(y, x);
  cv::Mat dense(sparse_m.size(), CV_32F);
  for (int y = 0; y < sparse_m.rows; ++y)
    for (int x = 0; x < sparse_m.cols; ++x) dense.at<float>(y, x) = depth_of_label[labels.at<int>(y, x)];
  return dense;
}

cv::Mat IpBasicFill(const cv::Mat& sparse_m, double max_depth_m) {
  CheckSparse(sparse_m, "ip_basic fill");
  RAYFUSION_CHECK(max_depth_m > 0, "ip_basic fill: max depth must be positive");
  const float max_depth = static_cast<float>(max_depth_m);
  // Invert so that near points win the max-based dilations (IP-Basic's key trick).
  cv::Mat depth = sparse_m.clone();
  const cv::Mat valid = depth > 0.1f;
  cv::Mat inverted = cv::Mat::zeros(depth.size(), CV_32F);
  cv::subtract(cv::Scalar(max_depth), depth, inverted, valid);
  inverted.setTo(0, inverted < 0);
  depth = inverted;
  cv::dilate(depth, depth, Diamond(5));
  cv::morphologyEx(depth, depth, cv::MORPH_CLOSE, cv::Mat::ones(5, 5, CV_8U));
  FillEmptyWithDilation(depth, cv::Mat::ones(7, 7, CV_8U));
  FillEmptyWithDilation(depth, cv::Mat::ones(31, 31, CV_8U));
  cv::Mat blurred;
  cv::medianBlur(depth, blurred, 5);
  blurred.copyTo(depth, depth > 0.1f);
  cv::GaussianBlur(depth, blurred, cv::Size(5, 5), 0);
  blurred.copyTo(depth, depth > 0.1f);
  cv::Mat out = cv::Mat::zeros(depth.size(), CV_32F);
  const cv::Mat filled = depth > 0.1f;
  cv::subtract(cv::Scalar(max_depth), depth, out, filled);
  // Very sparse inputs leave regions the 31x31 dilation cannot reach: nearest sample fills them.
  if (cv::countNonZero(filled) < out.rows * out.cols) {
    const cv::Mat nearest = NearestNeighborFill(sparse_m);
    nearest.copyTo(out, ~filled);
  }
  return out;
}

cv::Mat NeighbourFill(const cv::Mat& sparse_m) {
  CheckSparse(sparse_m, "neighbour fill");
  return DepthTensorToMat(NeighbourSampleFill(DepthMatToTensor(sparse_m)).narrow(1, 0, 1));
}

std::vector<std::string> BaselineNames() { return {"nearest", "ip_basic", "neighbours"}; }

cv::Mat RunBaseline(const std::string& name, const cv::Mat& sparse_m, double max_depth_m) {
  if (name == "nearest") return NearestNeighborFill(sparse_m);
  if (name == "ip_basic") return IpBasicFill(sparse_m, max_depth_m);
  if (name == "neighbours") return NeighbourFill(sparse_m);
  Fail("unknown baseline '", name, "'; known: nearest, ip_basic, neighbours");
}

}  // namespace rayfusion
