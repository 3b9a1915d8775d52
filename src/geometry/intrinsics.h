// Pinhole intrinsics in pixels. Convention (OpenCV, ScanNet, KITTI): pixel (u, v) has its centre at integer
// coordinates, so pixel u covers [u - 0.5, u + 0.5]. Resizing by s maps u to (u + 0.5) s - 0.5; the
// 1/4-resolution cost volume (4x4 blocks) is therefore Scaled(0.25, 0.25).
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <vector>

namespace at {
class Tensor;
}

namespace rayfusion {

struct Intrinsics {
  double fx_px = 0.0;
  double fy_px = 0.0;
  double cx_px = 0.0;
  double cy_px = 0.0;

  // From 9 numbers (row-major 3x3), 16 (4x4, ScanNet's intrinsic_*.txt) or 12 (3x4 projection P, KITTI).
  // `source` names the file in errors.
  static Intrinsics FromNumbers(const std::vector<double>& values, const std::string& source);
  // Reads FromNumbers from a text file of whitespace-separated numbers.
  static Intrinsics FromFile(const std::string& path);

  // Image resized by (sx, sy): pixel-centre aware.
  Intrinsics Scaled(double sx, double sy) const;
  // Image resized from from_w x from_h to to_w x to_h pixels.
  Intrinsics Resized(int from_w, int from_h, int to_w, int to_h) const;
  // Image cropped so that pixel (x0, y0) becomes (0, 0).
  Intrinsics Cropped(int x0, int y0) const;
  // Image of `width` pixels mirrored left-right (u -> width - 1 - u).
  Intrinsics FlippedHorizontally(int width) const;

  cv::Matx33d Matrix() const;
  // 3x3 float32 tensor [[fx,0,cx],[0,fy,cy],[0,0,1]].
  at::Tensor ToTensor() const;

  // Throws naming `source` unless every value is finite and fx, fy > 0.
  void Validate(const std::string& source) const;

  std::string ToString() const;
};

}  // namespace rayfusion
