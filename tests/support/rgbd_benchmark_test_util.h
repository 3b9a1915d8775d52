// Test recordings in the exact on-disk layouts of the TUM RGB-D benchmark and Microsoft 7-Scenes, written
// with OpenCV and plain text, for the tum / sevenscenes reader tests and the `rayfusion data` CLI test.
#pragma once

#include <gtest/gtest.h>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include "core/error.h"
#include "geometry/pose.h"
#include "support/testing.h"

namespace rayfusion::testing {

// --- TUM RGB-D: rgb.txt, depth.txt, groundtruth.txt, rgb/<t>.png, depth/<t>.png (uint16, value / 5000 = m). ---

// A timestamp as the benchmark writes it: seconds with 6 decimals.
inline std::string TumStamp(double t) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.6f", t);
  return buf;
}
// t as the reader sees it after TumStamp (rounded to the microsecond).
inline double TumRounded(double t) { return std::stod(TumStamp(t)); }

// The camera-to-world pose of the test trajectory at time t: a rotation about a fixed tilted axis at a
// constant rate and a translation linear in time, so that interpolating between any two groundtruth entries
// (linear translation, slerp) gives exactly PoseAt(t): the reader's pose can be checked to 1e-9.
inline Pose TumTestPose(double t, double rad_per_s = 0.8) {
  const double tau = t - 1000.0;
  const cv::Vec3d axis = cv::Vec3d(1, 2, 2) / 3.0;
  const double half = 0.5 * (0.3 + rad_per_s * tau);
  const double s = std::sin(half);
  return Pose::FromQuaternion(axis[0] * s, axis[1] * s, axis[2] * s, std::cos(half),
                              cv::Vec3d(0.5 + 0.7 * tau, -0.2 * tau, 1.0 + 0.3 * tau), "TumTestPose");
}

// The quaternion (x y z w) of a rotation matrix, w >= 0 (for writing groundtruth.txt lines).
inline cv::Vec4d QuaternionOf(const cv::Matx33d& R) {
  const double w = 0.5 * std::sqrt(std::max(0.0, 1.0 + R(0, 0) + R(1, 1) + R(2, 2)));
  const double x = std::copysign(0.5 * std::sqrt(std::max(0.0, 1.0 + R(0, 0) - R(1, 1) - R(2, 2))), R(2, 1) - R(1, 2));
  const double y = std::copysign(0.5 * std::sqrt(std::max(0.0, 1.0 - R(0, 0) + R(1, 1) - R(2, 2))), R(0, 2) - R(2, 0));
  const double z = std::copysign(0.5 * std::sqrt(std::max(0.0, 1.0 - R(0, 0) - R(1, 1) + R(2, 2))), R(1, 0) - R(0, 1));
  return cv::Vec4d(x, y, z, w);
}

// A groundtruth.txt line "timestamp tx ty tz qx qy qz qw" for `pose` at t.
inline std::string TumGroundTruthLine(double t, const Pose& pose) {
  const cv::Vec4d q = QuaternionOf(pose.R());
  char buf[256];
  std::snprintf(buf, sizeof(buf), "%s %.9f %.9f %.9f %.12f %.12f %.12f %.12f\n", TumStamp(t).c_str(), pose.t()[0],
                pose.t()[1], pose.t()[2], q[0], q[1], q[2], q[3]);
  return buf;
}

// The depth png value of depth frame i at pixel (u, v) (0 at (0, 0): invalid).
inline uint16_t TumTestDepthValue(int i, int u, int v) {
  return u == 0 && v == 0 ? 0 : static_cast<uint16_t>(5000 + 250 * i + 11 * u + 7 * v);
}

// A TUM sequence folder: depth frame i at depth_times[i], colour frame j at rgb_times[j] (a solid colour
// (200, 100, j) in RGB order, so a test can tell which colour frame a depth frame was paired with),
// groundtruth entries of TumTestPose at gt_times (no groundtruth.txt when gt_times is empty).
struct TumTestRecording {
  cv::Size size{64, 48};
  std::vector<double> depth_times, rgb_times, gt_times;
  double rad_per_s = 0.8;

  void Write(const std::filesystem::path& dir) const {
    std::string rgb_txt = "# color images\n# file: 'rgbd_dataset_test.bag'\n# timestamp filename\n";
    for (size_t j = 0; j < rgb_times.size(); ++j) {
      const std::string name = "rgb/" + TumStamp(rgb_times[j]) + ".png";
      rgb_txt += TumStamp(rgb_times[j]) + " " + name + "\n";
      std::filesystem::create_directories(dir / "rgb");
      ASSERT_TRUE(cv::imwrite((dir / name).string(), cv::Mat(size, CV_8UC3, cv::Scalar(static_cast<double>(j), 100, 200))));
    }
    std::string depth_txt = "# depth maps\n# file: 'rgbd_dataset_test.bag'\n# timestamp filename\n";
    for (size_t i = 0; i < depth_times.size(); ++i) {
      const std::string name = "depth/" + TumStamp(depth_times[i]) + ".png";
      depth_txt += TumStamp(depth_times[i]) + " " + name + "\n";
      cv::Mat depth(size, CV_16UC1);
      for (int v = 0; v < size.height; ++v)
        for (int u = 0; u < size.width; ++u) depth.at<uint16_t>(v, u) = TumTestDepthValue(static_cast<int>(i), u, v);
      std::filesystem::create_directories(dir / "depth");
      ASSERT_TRUE(cv::imwrite((dir / name).string(), depth));
    }
    WriteFile(dir / "rgb.txt", rgb_txt);
    WriteFile(dir / "depth.txt", depth_txt);
    if (gt_times.empty()) return;
    std::string gt = "# ground truth trajectory\n# file: 'rgbd_dataset_test.bag'\n# timestamp tx ty tz qx qy qz qw\n";
    for (double t : gt_times) gt += TumGroundTruthLine(t, TumTestPose(TumRounded(t), rad_per_s));
    WriteFile(dir / "groundtruth.txt", gt);
  }
};

// n depth frames about 10 Hz apart with jitter, each with a colour frame a few ms away, groundtruth at
// 100 Hz (offset from the images) around all of them.
inline TumTestRecording SimpleTumRecording(int n, cv::Size size = cv::Size(64, 48)) {
  TumTestRecording r;
  r.size = size;
  const double jitter[] = {0.0031, -0.0024, 0.0007, 0.0042, -0.0013};
  const double offset[] = {0.004, -0.006, 0.009, -0.003, 0.0055};
  for (int i = 0; i < n; ++i) {
    const double t = 1000.0 + 0.1 * i + jitter[i % 5];
    r.depth_times.push_back(t);
    r.rgb_times.push_back(t + offset[i % 5]);
  }
  for (double t = 999.9573; t < 1000.0 + 0.1 * n + 0.05; t += 0.01) r.gt_times.push_back(t);
  return r;
}

// --- Microsoft 7-Scenes: <scene>/seq-XX/frame-XXXXXX.{color.png,depth.png,pose.txt}, Train/TestSplit.txt. ---

// The pose of frame i of sequence seq (camera-to-world).
inline Pose SevenScenesTestPose(int seq, int i) {
  const double a = 0.05 * i + 0.2 * seq, c = std::cos(a), s = std::sin(a);
  return Pose(cv::Matx33d(c, -s, 0, s, c, 0, 0, 0, 1), cv::Vec3d(0.1 * i, 0.01 * seq, -0.02 * i));
}

// Depth in mm of frame i at (u, v): 65535 (invalid) at (0, 0) and 0 at (1, 0).
inline uint16_t SevenScenesTestDepthMm(int seq, int i, int u, int v) {
  if (v == 0 && u == 0) return 65535;
  if (v == 0 && u == 1) return 0;
  return static_cast<uint16_t>(800 + 100 * seq + 10 * i + u + v);
}

// A 4x4 pose as 7-Scenes writes it: "%.7e" numbers with 3-digit exponents, tab-separated with a trailing
// tab, 4 lines.
inline std::string SevenScenesPoseText(const Pose& pose) {
  const cv::Matx44d M = pose.Matrix();
  std::string text;
  for (int r = 0; r < 4; ++r) {
    for (int c = 0; c < 4; ++c) {
      char buf[64];
      std::snprintf(buf, sizeof(buf), "%.9e", M(r, c));
      std::string number = buf;
      const size_t e = number.find('e');
      number.insert(e + 2, "0");  // e-01 -> e-001 (as the dataset's files)
      text += number + "\t";
    }
    text += "\n";
  }
  return text;
}

inline std::string SevenScenesFrameName(int i) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "frame-%06d", i);
  return buf;
}

// Frames 0..n-1 of <scene>/seq-<NN>, 640x480: colour (10, 20 + i, 30 + seq) in RGB order, depth, pose.
inline void WriteSevenScenesSequence(const std::filesystem::path& scene, int seq, int n) {
  char folder[16];
  std::snprintf(folder, sizeof(folder), "seq-%02d", seq);
  const std::filesystem::path dir = scene / folder;
  std::filesystem::create_directories(dir);
  for (int i = 0; i < n; ++i) {
    const std::string name = SevenScenesFrameName(i);
    cv::Mat depth(480, 640, CV_16UC1);
    for (int v = 0; v < depth.rows; ++v)
      for (int u = 0; u < depth.cols; ++u) depth.at<uint16_t>(v, u) = SevenScenesTestDepthMm(seq, i, u, v);
    ASSERT_TRUE(cv::imwrite((dir / (name + ".depth.png")).string(), depth));
    ASSERT_TRUE(cv::imwrite((dir / (name + ".color.png")).string(), cv::Mat(480, 640, CV_8UC3, cv::Scalar(30 + seq, 20 + i, 10))));
    WriteFile(dir / (name + ".pose.txt"), SevenScenesPoseText(SevenScenesTestPose(seq, i)));
  }
}

}  // namespace rayfusion::testing
