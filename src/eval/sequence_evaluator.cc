#include "eval/sequence_evaluator.h"

#include <spdlog/spdlog.h>

#include <chrono>

#include "core/config.h"
#include "core/error.h"
#include "core/option_binder.h"
#include "data/batch.h"
#include "data/clip_dataset.h"
#include "data/sequence_dataset.h"
#include "data/sparse_sampler.h"
#include "eval/interpolation_baselines.h"
#include "eval/sequence_stepper.h"

namespace rayfusion {

namespace {

using Clock = std::chrono::steady_clock;

double Seconds(Clock::time_point since) {
  return std::chrono::duration<double>(Clock::now() - since).count();
}

// Visits every evaluated frame in order; `run` returns the prediction of one frame.
template <typename RunFrame>
EvaluationResult Stream(const std::string& method, const SequenceDataset& dataset, const SparseSampler& sampler,
                        const EvaluationOptions& options, const FrameCallback& callback, RunFrame&& run) {
  EvaluationResult result;
  result.method = method;
  MetricAccumulator acc;
  const std::vector<double>& edges = options.metric.distance_bands_m;
  // Bands pool their pixels: a frame with a handful of pixels in a band (a few far ones at a depth edge)
  // would otherwise weigh as much as one full of it.
  std::vector<MetricAccumulator> band_acc(edges.empty() ? 0 : edges.size() - 1,
                                          MetricAccumulator(MetricAccumulator::Pooling::kPooledOverPixels));
  double total_time = 0;
  int64_t timed = 0, visited = 0;
  for (int64_t s = 0; s < dataset.NumSequences(); ++s) {
    const SequenceInfo& info = dataset.Sequence(s);
    int64_t n = info.num_frames;
    if (options.max_frames_per_sequence > 0) n = std::min(n, options.max_frames_per_sequence);
    bool first = true;
    std::string first_frame;  // the sequence's first frame, and its size
    cv::Size sequence_size;
    for (int64_t f = 0; f < n; ++f) {
      if (options.max_frames_total > 0 && visited >= options.max_frames_total) break;
      ++visited;
      Frame frame = LoadEvalFrame(dataset, s, f, sampler, options.seed);
      // The fused state is a volume of the first frame's size (and an export takes one size only), so a
      // recording that changes resolution mid-sequence is refused here rather than deep inside the model.
      if (first) {
        first_frame = StrCat("frame ", frame.index, " (id ", frame.frame_id, ")");
        sequence_size = frame.rgb.size();
      }
      RAYFUSION_CHECK(frame.rgb.size() == sequence_size, dataset.Name(), ": ", DescribeFrame(frame), " is ",
                      frame.width(), "x", frame.height(), " but its ", first_frame, " is ", sequence_size.width, "x",
                      sequence_size.height, ": all frames of a sequence must have one size (resize the images, "
                      "with K scaled to match, or split the recording into sequences of one size)");
      FrameResult fr;
      fr.sequence_id = frame.sequence_id;
      fr.frame_id = frame.frame_id;
      fr.index = frame.index;
      fr.sparse_points = cv::countNonZero(frame.sparse_depth_m > 0);
      torch::Tensor confidence;
      const auto start = Clock::now();
      const torch::Tensor depth = run(frame, first, fr, confidence, result.notes);
      fr.time_s = Seconds(start);
      first = false;
      total_time += fr.time_s;
      ++timed;
      if (!frame.gt_depth_m.empty()) {
        const torch::Tensor gt = DepthMatToTensor(frame.gt_depth_m);
        fr.metrics = ComputeDepthMetrics(depth, gt, options.metric);
        acc.Add(fr.metrics);
        if (!band_acc.empty()) {
          const std::vector<DepthMetrics> bands = ComputeBandMetrics(depth, gt, options.metric);
          for (size_t b = 0; b < bands.size(); ++b) band_acc[b].Add(bands[b]);
        }
      }
      if (callback) callback(frame, depth, confidence, fr);
      result.per_frame.push_back(fr);
    }
  }
  result.mean = acc.Mean();
  result.frames = acc.frames();
  for (size_t b = 0; b < band_acc.size(); ++b)
    result.bands.push_back({edges[b], edges[b + 1], band_acc[b].Mean(), band_acc[b].frames()});
  result.mean_time_s = timed ? total_time / timed : 0.0;
  return result;
}

}  // namespace

void EvaluationOptions::Bind(OptionBinder& b) {
  metric.Bind(b);
  b.Int("eval.max_frames", &max_frames_per_sequence, "frames evaluated per sequence (0 = all)", 0, kUnbounded);
  b.Bool("eval.single_view", &single_view, "drop the fused state every frame (the paper's single-view 'S' rows)");
  b.Int("eval.state_reset_every", &state_reset_every,
        "restart the fused state every N frames of a sequence (0 = never: the recurrent state of the paper); "
        "shows whether a state fused over many frames drifts from what training clips showed the model",
        0, kUnbounded);
  b.Enum("eval.output", &coarse_output,
         "which depth of the model is scored and written: refined (the final output) or coarse (the regression D_t "
         "before refinement, to see what each stage contributes)",
         {{"refined", false}, {"coarse", true}});
  b.Strs("eval.baselines", &baselines, "reference baselines evaluated beside the model: nearest | ip_basic | neighbours");
  b.Int("eval.max_frame_pixels", &max_frame_pixels,
        "largest frame (width x height, pixels) the model is run on; a larger one is an error naming the frame before "
        "any memory is spent on it (the step's memory grows with the pixels: 384x512 peaks near 0.45 GiB in fp32); "
        "resize such recordings with data.resize.*",
        1, kUnbounded);
  b.Real("eval.max_pose_jump_m", &max_pose_jump_m, "a frame whose camera moved more than this from the previous one runs single-view, metres", 0.0, kUnbounded);
  b.Int("system.seed", &seed);  // core/system_info.h
}

StepInput ToStepInput(const FrameBatch& batch) {
  StepInput input;
  input.rgb = batch.rgb;
  input.sparse_depth_m = batch.sparse_depth_m;
  input.K = batch.K;
  input.cam_to_world = batch.cam_to_world;
  return input;
}

torch::Tensor DepthMatToTensor(const cv::Mat& depth_m) {
  RAYFUSION_CHECK(depth_m.type() == CV_32F, "depth map must be CV_32F metres");
  // One copy: from_blob needs contiguous rows, and the tensor must own its memory.
  const cv::Mat contiguous = depth_m.isContinuous() ? depth_m : depth_m.clone();
  return torch::from_blob(contiguous.data, {1, 1, depth_m.rows, depth_m.cols}, torch::kFloat32).clone();
}

cv::Mat DepthTensorToMat(const torch::Tensor& depth_m) {
  const torch::Tensor t = depth_m.detach().to(torch::kCPU, torch::kFloat32).contiguous();
  RAYFUSION_CHECK(t.numel() == t.size(-1) * t.size(-2), "DepthTensorToMat: expected one depth map, got ", t.sizes());
  cv::Mat m(static_cast<int>(t.size(-2)), static_cast<int>(t.size(-1)), CV_32F);
  std::memcpy(m.data, t.data_ptr<float>(), sizeof(float) * t.numel());
  return m;
}

EvaluationResult EvaluateModel(DepthVideoModelImpl& model, const SequenceDataset& dataset,
                               const SparseSampler& sampler, const EvaluationOptions& options,
                               const FrameCallback& callback) {
  const bool was_training = model.is_training();
  model.eval();
  torch::NoGradGuard no_grad;
  SequenceStepper stepper(model, options);
  auto run = [&](const Frame& frame, bool first, FrameResult& fr, torch::Tensor& confidence,
                 std::vector<std::string>& notes) {
    SteppedFrame stepped = stepper.Step(frame, first);
    if (!stepped.note.empty()) {
      spdlog::warn("{}", stepped.note);
      notes.push_back(stepped.note);
    }
    fr.fused = stepped.fused;
    confidence = stepped.output.confidence;
    return stepped.depth_m;
  };
  std::string method = options.coarse_output ? model.Name() + " coarse" : model.Name();
  if (options.single_view) method += " (single-view)";
  else if (options.state_reset_every > 0) method += StrCat(" (state reset every ", options.state_reset_every, ")");
  EvaluationResult result = Stream(method, dataset, sampler, options, callback, run);
  if (was_training) model.train();
  return result;
}

EvaluationResult EvaluateBaseline(const std::string& baseline, const SequenceDataset& dataset,
                                  const SparseSampler& sampler, const EvaluationOptions& options, double max_depth_m,
                                  const FrameCallback& callback, const SampleAccumulationOptions& accumulation) {
  torch::Tensor samples, previous_cam_to_world;  // the carried samples (sample accumulation only)
  auto run = [&](const Frame& frame, bool first, FrameResult&, torch::Tensor& confidence, std::vector<std::string>&) {
    cv::Mat sparse_depth_m = frame.sparse_depth_m;
    if (accumulation.enabled()) {
      const FrameBatch batch = MakeFrameBatch({frame});
      samples = CarrySamples(first || !frame.has_pose ? torch::Tensor() : samples, previous_cam_to_world,
                             torch::Tensor(), batch.sparse_depth_m, batch.cam_to_world, batch.K, accumulation, 0.0,
                             max_depth_m);
      previous_cam_to_world = batch.cam_to_world;
      sparse_depth_m = DepthTensorToMat(samples.narrow(1, 0, 1));
    }
    const torch::Tensor depth = DepthMatToTensor(RunBaseline(baseline, sparse_depth_m, max_depth_m));
    confidence = torch::ones_like(depth);
    return depth;
  };
  return Stream(baseline, dataset, sampler, options, callback, run);
}

}  // namespace rayfusion
