#include "eval/depth_visualization.h"

#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>

#include "core/error.h"
#include "core/file_util.h"
#include "support/testing.h"

namespace rayfusion {
namespace {

TEST(DepthVisualization, Png16RoundTripsAtTheStatedScale) {
  testing::TempDir dir;
  cv::Mat depth(4, 5, CV_32F, cv::Scalar(2.5f));
  depth.at<float>(0, 0) = 0.0f;
  const std::string path = (dir / "d.png").string();
  WriteDepthPng16(path, depth, 256.0);
  const cv::Mat back = cv::imread(path, cv::IMREAD_UNCHANGED);
  ASSERT_EQ(back.type(), CV_16U);
  EXPECT_EQ(back.at<uint16_t>(1, 1), 640);
  EXPECT_EQ(back.at<uint16_t>(0, 0), 0);
  // 300 m does not fit a x256 png.
  cv::Mat far(4, 5, CV_32F, cv::Scalar(300.0f));
  EXPECT_THROW(WriteDepthPng16(path, far, 256.0), Error);
}

TEST(DepthVisualization, ColorizeMarksInvalidBlackAndRangeFollowsPercentiles) {
  cv::Mat depth(2, 2, CV_32F, cv::Scalar(1.0f));
  depth.at<float>(0, 0) = 0.0f;
  depth.at<float>(1, 1) = 5.0f;
  const cv::Mat c = ColorizeDepth(depth, {1.0, 5.0});
  EXPECT_EQ(c.at<cv::Vec3b>(0, 0), cv::Vec3b(0, 0, 0));
  EXPECT_NE(c.at<cv::Vec3b>(0, 1), c.at<cv::Vec3b>(1, 1));
  VisualizationOptions o;
  o.percentile_low = 0;
  o.percentile_high = 100;
  const ColorRange r = o.RangeFor(depth);
  EXPECT_FLOAT_EQ(r.min_m, 1.0);
  EXPECT_FLOAT_EQ(r.max_m, 5.0);
}

TEST(DepthVisualization, PlyHasOneVertexPerValidSampledPixel) {
  testing::TempDir dir;
  cv::Mat depth(4, 4, CV_32F, cv::Scalar(2.0f));
  depth.at<float>(0, 0) = 0.0f;
  cv::Mat rgb(4, 4, CV_8UC3, cv::Scalar(10, 20, 30));
  const std::string path = (dir / "p.ply").string();
  WritePointCloudPly(path, depth, rgb, Intrinsics{2, 2, 1.5, 1.5}, 1);
  const std::string text = ReadTextFile(path);
  EXPECT_NE(text.find("element vertex 15"), std::string::npos);
  EXPECT_EQ(text.size() - (text.find("end_header\n") + 11), 15u * 15u);
}

}  // namespace
}  // namespace rayfusion
