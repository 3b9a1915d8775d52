// Streams a recording in RayFusion's `folder` layout (K.txt, rgb/, sparse/ uint16 mm, optional gt/, optional
// poses.txt of 16 numbers a line) through rayfusion::DepthCompleter, frame by frame, and writes each depth as
// OUT_DIR/<stem>.npy (float32 metres). Prints per-frame time and, where gt/ exists, the MAE.
//   rayfusion_stream MODEL.pt RECORDING OUT_DIR [fp32|bf16|auto] [threads]
#include <rayfusion/depth_completer.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <string>
#include <vector>

namespace fs = std::filesystem;

// NumPy's .npy format 1.0 for an H x W float32 map.
void WriteNpy(const fs::path& path, const cv::Mat& m) {
  std::string header = "{'descr': '<f4', 'fortran_order': False, 'shape': (" + std::to_string(m.rows) + ", " +
                       std::to_string(m.cols) + "), }";
  header.append(63 - (10 + header.size()) % 64, ' ') += '\n';
  const uint16_t length = static_cast<uint16_t>(header.size());
  std::ofstream out(path, std::ios::binary);
  out.write("\x93NUMPY\x01\x00", 8).write(reinterpret_cast<const char*>(&length), 2) << header;
  for (int r = 0; r < m.rows; ++r) out.write(m.ptr<const char>(r), m.cols * sizeof(float));
}

cv::Mat ReadMetres(const fs::path& png) {  // uint16 millimetres -> float metres, 0 = none
  cv::Mat mm = cv::imread(png.string(), cv::IMREAD_UNCHANGED), m;
  mm.convertTo(m, CV_32F, 1.0 / 1000.0);
  return m;
}

int main(int argc, char** argv) try {
  if (argc < 4) return std::cerr << "usage: rayfusion_stream MODEL.pt RECORDING OUT_DIR [precision] [threads]\n", 2;
  const fs::path root = argv[2], out = argv[3];
  rayfusion::CompleterOptions options;
  if (argc > 4) options.precision = argv[4];
  if (argc > 5) options.threads = std::stoi(argv[5]);
  rayfusion::DepthCompleter completer = rayfusion::DepthCompleter::Open(argv[1], options);

  double k[9];
  std::ifstream k_file(root / "K.txt");
  for (double& v : k) k_file >> v;
  std::vector<std::string> stems;  // natural order: by number where the stems are numbers
  for (const auto& e : fs::directory_iterator(root / "rgb")) stems.push_back(e.path().stem().string());
  std::sort(stems.begin(), stems.end(), [](const std::string& a, const std::string& b) {
    return a.size() != b.size() ? a.size() < b.size() : a < b;
  });
  std::ifstream poses(root / "poses.txt");
  fs::create_directories(out);
  for (const std::string& stem : stems) {
    rayfusion::DepthFrame frame;
    fs::path rgb = root / "rgb" / (stem + ".png");
    if (!fs::exists(rgb)) rgb.replace_extension(".jpg");
    frame.color = cv::imread(rgb.string(), cv::IMREAD_COLOR);
    frame.sparse_depth_m = ReadMetres(root / "sparse" / (stem + ".png"));
    frame.intrinsics = {k[0], k[4], k[2], k[5]};
    cv::Matx44d pose;
    if (poses.is_open() && std::all_of(pose.val, pose.val + 16, [&](double& v) { return bool(poses >> v); }))
      frame.cam_to_world = pose;
    const rayfusion::DepthResult r = completer.Complete(frame);
    WriteNpy(out / (stem + ".npy"), r.depth_m);
    std::printf("%s: %dx%d, %s, %.1f ms", stem.c_str(), r.depth_m.cols, r.depth_m.rows,
                r.fused ? "fused" : "single-view", r.time_ms);
    if (fs::exists(root / "gt" / (stem + ".png"))) {  // GT resized by nearest pixel when the model resized frames
      cv::Mat gt = ReadMetres(root / "gt" / (stem + ".png"));
      if (gt.size() != r.depth_m.size()) cv::resize(gt, gt, r.depth_m.size(), 0, 0, cv::INTER_NEAREST);
      const cv::Mat valid = gt > 0;
      std::printf(", MAE %.1f mm", 1000.0 * cv::mean(cv::abs(r.depth_m - gt), valid)[0]);
    }
    std::printf("\n");
  }
  return 0;
} catch (const rayfusion::Error& e) {
  std::cerr << "error: " << e.what() << "\n";
  return 1;
}
