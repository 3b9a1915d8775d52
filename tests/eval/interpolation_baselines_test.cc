#include "eval/interpolation_baselines.h"

#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>

#include "core/error.h"

namespace rayfusion {
namespace {

TEST(NearestNeighborFill, EveryPixelTakesTheClosestSample) {
  cv::Mat sparse = cv::Mat::zeros(10, 20, CV_32F);
  sparse.at<float>(2, 2) = 1.0f;
  sparse.at<float>(7, 17) = 3.0f;
  const cv::Mat dense = NearestNeighborFill(sparse);
  EXPECT_FLOAT_EQ(dense.at<float>(0, 0), 1.0f);
  EXPECT_FLOAT_EQ(dense.at<float>(3, 6), 1.0f);
  EXPECT_FLOAT_EQ(dense.at<float>(9, 19), 3.0f);
  EXPECT_FLOAT_EQ(dense.at<float>(6, 14), 3.0f);
  EXPECT_EQ(cv::countNonZero(dense > 0), 200);
}

TEST(IpBasicFill, DenseOutputCloseToAPlane) {
  // A slanted plane sampled at 2 % of pixels: the fill must be dense and close to the plane.
  cv::Mat gt(60, 80, CV_32F);
  for (int y = 0; y < gt.rows; ++y)
    for (int x = 0; x < gt.cols; ++x) gt.at<float>(y, x) = 2.0f + 0.02f * x;
  cv::Mat sparse = cv::Mat::zeros(gt.size(), CV_32F);
  cv::RNG rng(3);
  for (int i = 0; i < 96; ++i) {
    const int y = rng.uniform(0, gt.rows), x = rng.uniform(0, gt.cols);
    sparse.at<float>(y, x) = gt.at<float>(y, x);
  }
  const cv::Mat dense = IpBasicFill(sparse, 10.0);
  EXPECT_EQ(cv::countNonZero(dense > 0), gt.rows * gt.cols);
  cv::Mat err;
  cv::absdiff(dense, gt, err);
  EXPECT_LT(cv::mean(err)[0], 0.15);
  const cv::Mat nearest = NearestNeighborFill(sparse);
  cv::absdiff(nearest, gt, err);
  EXPECT_LT(cv::mean(err)[0], 0.15);
}

TEST(Baselines, EmptySparseMapAndUnknownNameAreErrors) {
  const cv::Mat empty = cv::Mat::zeros(4, 4, CV_32F);
  EXPECT_THROW(NearestNeighborFill(empty), Error);
  EXPECT_THROW(IpBasicFill(empty, 10.0), Error);
  EXPECT_THROW(NeighbourFill(empty), Error);
  cv::Mat one = empty.clone();
  one.at<float>(0, 0) = 1.0f;
  EXPECT_THROW(RunBaseline("bilinear", one, 10.0), Error);
  EXPECT_EQ(RunBaseline("nearest", one, 10.0).at<float>(3, 3), 1.0f);
}

TEST(NeighbourFill, BlendsTheTwoSamplesHalfWayWhereNearestFillPicksOne) {
  cv::Mat sparse = cv::Mat::zeros(1, 9, CV_32F);
  sparse.at<float>(0, 0) = 2.0f;
  sparse.at<float>(0, 8) = 4.0f;
  const cv::Mat dense = RunBaseline("neighbours", sparse, 10.0);
  ASSERT_EQ(dense.size(), sparse.size());
  EXPECT_FLOAT_EQ(dense.at<float>(0, 0), 2.0f);
  EXPECT_NEAR(dense.at<float>(0, 4), 3.0f, 1e-5);
  EXPECT_FLOAT_EQ(dense.at<float>(0, 8), 4.0f);
  // A non-contiguous view (a column slice) reads the same.
  cv::Mat wide = cv::Mat::zeros(1, 12, CV_32F);
  sparse.copyTo(wide.colRange(2, 11));
  EXPECT_NEAR(NeighbourFill(wide.colRange(2, 11)).at<float>(0, 4), 3.0f, 1e-5);
}

}  // namespace
}  // namespace rayfusion
