// RayFusion's streaming API: dense depth for a video, frame by frame, from colour, sparse depth in metres,
// intrinsics and (optionally) camera poses, with the state fused from frame to frame kept inside. Installed
// as <rayfusion/depth_completer.h>; a program compiles with OpenCV only and links librayfusion.so
// (CMake: find_package(RayFusion) and RayFusion::rayfusion; pkg-config: rayfusion). Reference: docs/api.md.
//
//   auto completer = rayfusion::DepthCompleter::Open("best.pt");   // a checkpoint or a `rayfusion export`
//   rayfusion::DepthFrame frame;
//   frame.color = bgr;  frame.sparse_depth_m = sparse;  frame.intrinsics = {fx, fy, cx, cy};
//   frame.cam_to_world = pose;                                        // optional: without it, no fusion
//   rayfusion::DepthResult r = completer.Complete(frame);             // r.depth_m, r.confidence, r.time_ms
//
// Every call reads and writes the same values as `rayfusion infer` on the same frames and model (it runs the
// same library code). Errors are rayfusion::Error naming the input.
#pragma once

#include <opencv2/core.hpp>

#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "rayfusion/error.h"

#if defined(__GNUC__)
#define RAYFUSION_API __attribute__((visibility("default")))
#else
#define RAYFUSION_API
#endif

namespace rayfusion {

// Pinhole intrinsics of the colour image, in pixels at its resolution (pixel centres at integer (u, v)).
struct CameraIntrinsics {
  double fx_px = 0.0;
  double fy_px = 0.0;
  double cx_px = 0.0;
  double cy_px = 0.0;
};

// One sparse depth measurement: image coordinates in pixels (of the colour image) and depth along the
// optical axis (z) in metres.
struct SparseSample {
  double u_px = 0.0;
  double v_px = 0.0;
  double depth_m = 0.0;
};

// One frame of the video. Give the sparse depth as a map or as samples, not both.
struct DepthFrame {
  cv::Mat color;                              // CV_8UC3, BGR (what cv::imread returns)
  cv::Mat sparse_depth_m;                     // CV_32F metres, color's size, 0 = no sample
  std::vector<SparseSample> samples;          // or: samples, each put on the pixel nearest to (u_px, v_px)
  CameraIntrinsics intrinsics;                // at color's resolution
  std::optional<cv::Matx44d> cam_to_world;    // camera-to-world, metres (rigid); absent: no fusion this frame
};

struct DepthResult {
  cv::Mat depth_m;              // CV_32F metres, dense, at the model's input size (see `intrinsics`)
  cv::Mat confidence;           // CV_32F in [0, 1], same size
  CameraIntrinsics intrinsics;  // the intrinsics of depth_m: the frame's, scaled when the model's config
                                // resizes frames at load (data.resize, as `rayfusion infer` does)
  bool fused = false;           // whether the previous frame's state was fused into this one
  std::string note;             // why this frame ran single-view or restarted the state ("" otherwise)
  double time_ms = 0.0;         // wall time of this Complete call, milliseconds
};

struct CompleterOptions {
  std::string precision = "auto";  // fp32 | bf16 | auto (bf16 where the CPU has native AVX-512 BF16)
  int threads = 0;                 // compute threads; 0 = all cores (the library's default)
  std::string log_level = "warn";  // the library's log: trace | debug | info | warn | error | off
};

// Not thread-safe: call one DepthCompleter from one thread at a time. Precision and thread count are
// process-wide settings of LibTorch: every DepthCompleter of a process applies its own before each frame.
class RAYFUSION_API DepthCompleter {
 public:
  // `path`: a training checkpoint (`rayfusion train`'s .pt, with its config inside) or a TorchScript export
  // (`rayfusion export`; runs fp32, at the one size it was traced for). Throws rayfusion::Error when the file
  // is missing, is neither, or holds a model the API cannot run, or when an option is invalid.
  static DepthCompleter Open(const std::string& path, const CompleterOptions& options = {});

  // Completes one frame and keeps the fused state for the next. A frame of another size than the previous
  // one starts a new sequence (the state is dropped; DepthResult::note says so). Throws rayfusion::Error
  // naming the bad input (empty or non-CV_8UC3 colour, a sparse map of another type or size, no sparse depth,
  // a sample outside the image or not positive, NaN / inf or non-positive focal lengths, a pose that is not
  // finite or not rigid, a size an export cannot run); the state is unchanged then.
  DepthResult Complete(const DepthFrame& frame);

  // Starts a new sequence: the next frame runs single-view.
  void Reset();

  std::string model_name() const;  // the registry variant, e.g. "rayfusion"
  std::string precision() const;   // what Complete computes in: "fp32" | "bf16"
  bool is_export() const;          // a TorchScript export rather than a checkpoint

  DepthCompleter(DepthCompleter&&) noexcept;
  DepthCompleter& operator=(DepthCompleter&&) noexcept;
  ~DepthCompleter();

 private:
  struct Impl;
  explicit DepthCompleter(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace rayfusion
