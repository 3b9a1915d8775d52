// The streaming API over the library's own inference path: a frame becomes the internal Frame that the
// folder reader would have produced (RGB order, metres, K, pose), is resized as data.resize says
// (ResizedDataset's ResizeFrame), gets the evaluation sparse policy (SparseSampler) and runs through the
// SequenceStepper that EvaluateModel runs for `rayfusion eval` and `infer`. So values are infer's.
//
// The internal headers come first: core/error.h defines rayfusion::Error, which <rayfusion/error.h> then
// leaves alone (see there).
#include <ATen/Parallel.h>
#include <opencv2/imgproc.hpp>
#include <torch/torch.h>

#include <chrono>
#include <filesystem>
#include <optional>

#include "core/config.h"
#include "core/error.h"
#include "core/option_binder.h"
#include "data/frame.h"
#include "data/frame_resize.h"
#include "data/sparse_sampler.h"
#include "eval/sequence_evaluator.h"
#include "eval/sequence_stepper.h"
#include "models/compute_precision.h"
#include "models/torchscript_export.h"
#include "train/checkpoint.h"
#include "train/checkpoint_model.h"

#include "rayfusion/depth_completer.h"

namespace rayfusion {

namespace fs = std::filesystem;

namespace {

using Clock = std::chrono::steady_clock;

// Every failure leaves the API as rayfusion::Error: LibTorch's and OpenCV's own exceptions are wrapped,
// naming the call, so that a caller catches one type.
template <typename Fn>
auto AtBoundary(const char* where, Fn&& fn) -> decltype(fn()) {
  try {
    return fn();
  } catch (const Error&) {
    throw;
  } catch (const c10::Error& e) {
    throw Error(StrCat(where, ": ", e.what_without_backtrace()));
  } catch (const std::exception& e) {
    throw Error(StrCat(where, ": ", e.what()));
  }
}

bool Finite(double v) { return std::isfinite(v); }

std::string SizeText(cv::Size s) { return StrCat(s.width, "x", s.height); }

}  // namespace

struct DepthCompleter::Impl {
  std::string path;
  Config cfg;
  DepthVideoModel model;
  bool is_export = false;
  TorchScriptMetadata export_metadata;
  EvaluationOptions eval;
  ResizeOptions resize;
  std::optional<SparseSampler> sampler;
  std::optional<SequenceStepper> stepper;
  ComputePrecision precision = ComputePrecision::kFp32;
  int threads = 0;
  // The sequence so far: whether a frame has run since the last reset, its input size, the next index.
  bool started = false;
  cv::Size input_size;
  int64_t next_index = 0;

  Frame ToFrame(const DepthFrame& in) const;
  // LibTorch's precision and thread count are process-wide: set this completer's before each frame.
  void ApplyProcessSettings() const {
    if (!is_export && GetComputePrecision() != precision) SetComputePrecision(precision);
    if (at::get_num_threads() != threads) at::set_num_threads(threads);
  }
};

Frame DepthCompleter::Impl::ToFrame(const DepthFrame& in) const {
  RAYFUSION_CHECK(!in.color.empty(), "DepthFrame::color is empty");
  RAYFUSION_CHECK(in.color.type() == CV_8UC3, "DepthFrame::color must be CV_8UC3 (8-bit BGR), not ",
                  cv::typeToString(in.color.type()));
  const cv::Size size = in.color.size();
  const CameraIntrinsics& k = in.intrinsics;
  RAYFUSION_CHECK(Finite(k.fx_px) && Finite(k.fy_px) && Finite(k.cx_px) && Finite(k.cy_px),
                  "DepthFrame::intrinsics hold NaN or inf (fx_px ", k.fx_px, ", fy_px ", k.fy_px, ", cx_px ", k.cx_px,
                  ", cy_px ", k.cy_px, ")");
  RAYFUSION_CHECK(k.fx_px > 0 && k.fy_px > 0, "DepthFrame::intrinsics: focal lengths must be positive pixels, got fx_px ",
                  k.fx_px, ", fy_px ", k.fy_px);
  Frame f;
  f.sequence_id = "stream";
  cv::cvtColor(in.color, f.rgb, cv::COLOR_BGR2RGB);  // the readers' order (data/reader_io.cc)
  f.K.fx_px = k.fx_px;
  f.K.fy_px = k.fy_px;
  f.K.cx_px = k.cx_px;
  f.K.cy_px = k.cy_px;
  RAYFUSION_CHECK(in.sparse_depth_m.empty() || in.samples.empty(),
                  "DepthFrame: give sparse_depth_m or samples, not both");
  if (!in.sparse_depth_m.empty()) {
    const cv::Mat& s = in.sparse_depth_m;
    RAYFUSION_CHECK(s.type() == CV_32F, "DepthFrame::sparse_depth_m must be CV_32F metres, not ", cv::typeToString(s.type()));
    RAYFUSION_CHECK(s.size() == size, "DepthFrame::sparse_depth_m is ", SizeText(s.size()), " but color is ", SizeText(size));
    cv::Point where;
    RAYFUSION_CHECK(cv::checkRange(s, true, &where, 0.0, std::numeric_limits<double>::max()),
                    "DepthFrame::sparse_depth_m holds ", s.at<float>(where), " at (u ", where.x, ", v ", where.y,
                    "): depths must be finite metres >= 0 (0 = no sample)");
    f.sparse_depth_m = s;
  } else {
    f.sparse_depth_m = cv::Mat::zeros(size, CV_32F);
    for (size_t i = 0; i < in.samples.size(); ++i) {
      const SparseSample& p = in.samples[i];
      const long u = std::lround(p.u_px), v = std::lround(p.v_px);
      RAYFUSION_CHECK(Finite(p.u_px) && Finite(p.v_px) && u >= 0 && v >= 0 && u < size.width && v < size.height,
                      "DepthFrame::samples[", i, "] at (u ", p.u_px, ", v ", p.v_px, ") px is outside the ",
                      SizeText(size), " image");
      RAYFUSION_CHECK(Finite(p.depth_m) && p.depth_m > 0, "DepthFrame::samples[", i, "] has depth ", p.depth_m,
                      " m: must be a positive finite number of metres");
      f.sparse_depth_m.at<float>(static_cast<int>(v), static_cast<int>(u)) = static_cast<float>(p.depth_m);
    }
  }
  RAYFUSION_CHECK(cv::countNonZero(f.sparse_depth_m > 0) > 0,
                  "DepthFrame has no sparse depth (sparse_depth_m all zero or empty, no samples): the model needs at "
                  "least one sample");
  f.has_pose = in.cam_to_world.has_value();
  if (f.has_pose) {
    const cv::Matx44d& M = *in.cam_to_world;
    for (int i = 0; i < 16; ++i)
      RAYFUSION_CHECK(Finite(M.val[i]), "DepthFrame::cam_to_world holds ", M.val[i], " at row ", i / 4, ", column ", i % 4,
                      ": must be finite");
    f.cam_to_world = Pose::FromMatrix(M, "DepthFrame::cam_to_world");  // the folder reader's check and rounding
  }
  return f;
}

DepthCompleter::DepthCompleter(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
DepthCompleter::DepthCompleter(DepthCompleter&&) noexcept = default;
DepthCompleter& DepthCompleter::operator=(DepthCompleter&&) noexcept = default;
DepthCompleter::~DepthCompleter() = default;

DepthCompleter DepthCompleter::Open(const std::string& path, const CompleterOptions& options) {
  return AtBoundary("DepthCompleter::Open", [&] {
    const std::string& p = options.precision;
    RAYFUSION_CHECK(p == "fp32" || p == "bf16" || p == "auto", "CompleterOptions::precision must be fp32, bf16 or auto, not '",
                    p, "'");
    RAYFUSION_CHECK(options.threads >= 0, "CompleterOptions::threads must be >= 0 (0 = all cores), not ", options.threads);
    RAYFUSION_CHECK(fs::exists(path), path, ": no such file (expected a checkpoint of `rayfusion train` or a "
                    "`rayfusion export` file)");
    RAYFUSION_CHECK(fs::is_regular_file(path), path, ": not a file (expected a checkpoint of `rayfusion train` or a "
                    "`rayfusion export` file)");
    auto impl = std::make_unique<Impl>();
    impl->path = path;
    // What `rayfusion infer --input` sets (the recording's own sparse depth), on the CPU build's device.
    const std::vector<std::string> overrides = {"data.eval_sparse.policy=dataset", "system.device=cpu",
                                                "system.precision=" + p,
                                                "system.threads=" + std::to_string(options.threads),
                                                "system.log_level=" + options.log_level};
    std::string not_checkpoint;
    std::optional<CheckpointInfo> info;
    try {
      info = ReadCheckpointInfo(path);
    } catch (const std::exception& e) {
      not_checkpoint = e.what();
    }
    if (info) {
      impl->cfg = ResolveConfigWithEmbedded("", overrides, info->config_yaml, path);
      impl->model = LoadModelFromCheckpoint(impl->cfg, path);  // BuildModel applies system.precision
      impl->precision = GetComputePrecision();
    } else {
      std::shared_ptr<TorchScriptModelImpl> exported;
      try {
        exported = LoadTorchScriptModel(path);
      } catch (const std::exception& e) {
        Fail(path, ": neither a checkpoint of `rayfusion train` (", not_checkpoint, ") nor a `rayfusion export` file (",
             e.what(), ")");
      }
      RAYFUSION_CHECK(p != "bf16", path, ": a TorchScript export runs in fp32 (it was traced in fp32); open it with "
                      "precision fp32 or auto, or open the checkpoint for bf16");
      const TorchScriptMetadata& m = exported->metadata();
      RAYFUSION_CHECK(m.batch_size == 1, path, " was exported for batches of ", m.batch_size,
                      " frames; the streaming API runs one frame at a time: export again with --batch 1");
      impl->cfg = ResolveConfigWithEmbedded("", overrides, exported->config_yaml(), path);
      impl->export_metadata = m;
      impl->model = exported;
      impl->is_export = true;
      impl->precision = ComputePrecision::kFp32;
    }
    impl->threads = at::get_num_threads();  // ApplySystemConfig's resolution of system.threads
    impl->eval = ReadOptions<EvaluationOptions>(impl->cfg);
    impl->resize = ReadOptions<ResizeOptions>(impl->cfg);
    impl->sampler.emplace(SparseSamplerOptions::FromConfig(impl->cfg, true));
    impl->model->eval();
    impl->stepper.emplace(*impl->model, impl->eval);
    return DepthCompleter(std::move(impl));
  });
}

DepthResult DepthCompleter::Complete(const DepthFrame& frame) {
  const auto start = Clock::now();
  return AtBoundary("DepthCompleter::Complete", [&] {
    Impl& s = *impl_;
    Frame f = s.ToFrame(frame);
    const cv::Size input_size = f.rgb.size();
    bool first = !s.started;
    std::string note;
    if (s.started && input_size != s.input_size) {
      note = StrCat("this frame is ", SizeText(input_size), ", the previous one ", SizeText(s.input_size),
                    ": a new sequence starts (the fused state is dropped)");
      first = true;
    }
    f.index = first ? 0 : s.next_index;
    f.frame_id = std::to_string(f.index);
    if (s.resize.enabled()) {
      const cv::Size out = s.resize.OutputSize(input_size);
      ResizeFrame(f, out.width, out.height);
    }
    if (s.is_export) {
      const TorchScriptMetadata& m = s.export_metadata;
      RAYFUSION_CHECK(f.width() == m.width_px && f.height() == m.height_px, s.path, " was exported for ", m.width_px,
                      "x", m.height_px, " frames, this frame is ", SizeText(input_size),
                      s.resize.enabled() ? StrCat(" (", f.width(), "x", f.height(), " after ", s.resize.Describe(), ")") : "",
                      ": export again with --width ", f.width(), " --height ", f.height());
    }
    s.sampler->Apply(f, s.eval.seed);
    s.ApplyProcessSettings();
    torch::NoGradGuard no_grad;
    SteppedFrame stepped = s.stepper->Step(f, first);
    s.started = true;
    s.input_size = input_size;
    s.next_index = f.index + 1;
    DepthResult r;
    r.depth_m = DepthTensorToMat(stepped.depth_m);
    r.confidence = DepthTensorToMat(stepped.output.confidence);
    r.intrinsics = {f.K.fx_px, f.K.fy_px, f.K.cx_px, f.K.cy_px};
    r.fused = stepped.fused;
    r.note = note.empty() ? stepped.note : note;
    r.time_ms = std::chrono::duration<double, std::milli>(Clock::now() - start).count();
    return r;
  });
}

void DepthCompleter::Reset() {
  impl_->stepper->Reset();
  impl_->started = false;
  impl_->next_index = 0;
}

std::string DepthCompleter::model_name() const { return impl_->model->Name(); }
std::string DepthCompleter::precision() const { return ComputePrecisionName(impl_->precision); }
bool DepthCompleter::is_export() const { return impl_->is_export; }

}  // namespace rayfusion
