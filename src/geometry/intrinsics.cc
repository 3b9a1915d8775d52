#include "geometry/intrinsics.h"

#include <torch/torch.h>

#include <cmath>

#include "core/error.h"
#include "core/file_util.h"

namespace rayfusion {

Intrinsics Intrinsics::FromNumbers(const std::vector<double>& v, const std::string& source) {
  Intrinsics K;
  if (v.size() == 9 || v.size() == 16 || v.size() == 12) {
    const size_t row = v.size() == 9 ? 3 : 4;  // 3x4 and 4x4 both have rows of 4
    // Every number, used or not (the last row, a 3x4's fourth column): NaN or infinity anywhere means a
    // corrupt file, not one to read around.
    for (double x : v) RAYFUSION_CHECK(std::isfinite(x), source, ": intrinsics contain NaN or infinity");
    K.fx_px = v[0];
    K.cx_px = v[2];
    K.fy_px = v[row + 1];
    K.cy_px = v[row + 2];
    RAYFUSION_CHECK(v[1] == 0.0 && v[row] == 0.0, source, ": intrinsics with skew are not supported");
  } else {
    Fail(source, ": intrinsics need 9 (3x3), 12 (3x4) or 16 (4x4) numbers, found ", v.size());
  }
  K.Validate(source);
  return K;
}

Intrinsics Intrinsics::FromFile(const std::string& path) { return FromNumbers(ReadNumbers(path), path); }

Intrinsics Intrinsics::Scaled(double sx, double sy) const {
  Intrinsics K;
  K.fx_px = fx_px * sx;
  K.fy_px = fy_px * sy;
  K.cx_px = (cx_px + 0.5) * sx - 0.5;
  K.cy_px = (cy_px + 0.5) * sy - 0.5;
  return K;
}

Intrinsics Intrinsics::Resized(int from_w, int from_h, int to_w, int to_h) const {
  RAYFUSION_CHECK(from_w > 0 && from_h > 0 && to_w > 0 && to_h > 0, "Intrinsics::Resized: sizes must be positive");
  return Scaled(static_cast<double>(to_w) / from_w, static_cast<double>(to_h) / from_h);
}

Intrinsics Intrinsics::Cropped(int x0, int y0) const {
  Intrinsics K = *this;
  K.cx_px -= x0;
  K.cy_px -= y0;
  return K;
}

Intrinsics Intrinsics::FlippedHorizontally(int width) const {
  Intrinsics K = *this;
  K.cx_px = (width - 1) - cx_px;
  return K;
}

cv::Matx33d Intrinsics::Matrix() const { return {fx_px, 0, cx_px, 0, fy_px, cy_px, 0, 0, 1}; }

torch::Tensor Intrinsics::ToTensor() const {
  return torch::tensor({fx_px, 0.0, cx_px, 0.0, fy_px, cy_px, 0.0, 0.0, 1.0}, torch::kFloat32).view({3, 3});
}

void Intrinsics::Validate(const std::string& source) const {
  RAYFUSION_CHECK(std::isfinite(fx_px) && std::isfinite(fy_px) && std::isfinite(cx_px) && std::isfinite(cy_px),
                  source, ": intrinsics contain NaN or infinity");
  RAYFUSION_CHECK(fx_px > 0 && fy_px > 0, source, ": focal lengths must be positive (fx=", fx_px, ", fy=", fy_px, ")");
}

std::string Intrinsics::ToString() const {
  return StrCat("fx=", fx_px, " fy=", fy_px, " cx=", cx_px, " cy=", cy_px);
}

}  // namespace rayfusion
