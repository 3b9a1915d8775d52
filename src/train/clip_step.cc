#include "train/clip_step.h"

#include <chrono>
#include <functional>

#include "core/config.h"
#include "core/error.h"
#include "core/option_binder.h"
#include "train/cpu_rng_state.h"

namespace rayfusion {

namespace {

using torch::autograd::AutogradContext;
using torch::autograd::variable_list;
using Clock = std::chrono::steady_clock;

double MsSince(Clock::time_point t) { return std::chrono::duration<double, std::milli>(Clock::now() - t).count(); }

struct FrameResult {
  StepOutput out;
  LossTerms terms;
};

FrameResult RunFrame(DepthVideoModelImpl& model, RayFusionLossImpl& loss, const StepInput& input,
                     const torch::Tensor& gt_m, const FusionState& previous, bool has_refinement,
                     std::map<std::string, double>* phase_ms) {
  auto start = Clock::now();
  FrameResult r;
  r.out = model.Step(input, previous);
  if (phase_ms) (*phase_ms)["forward"] += MsSince(start);
  start = Clock::now();
  r.terms = loss.forward(r.out.coarse_depth_m, r.out.depth_m, r.out.probabilities, gt_m, has_refinement);
  if (phase_ms) (*phase_ms)["loss"] += MsSince(start);
  return r;
}

// One frame of the clip as a function of the tensors through which gradients enter it: run once without
// a graph in forward, and again with it in backward. The replay sees the same random numbers (dropout) and
// leaves the model's buffers (BatchNorm statistics, already updated by the first run) as they were.
struct FrameSegment : torch::CustomClassHolder {
  std::function<variable_list(const variable_list&)> run;
  torch::nn::Module* model = nullptr;
  torch::Tensor rng_state;
};

class RecomputedFrame : public torch::autograd::Function<RecomputedFrame> {
 public:
  static variable_list forward(AutogradContext* ctx, c10::intrusive_ptr<FrameSegment> segment, at::TensorList inputs) {
    ctx->set_materialize_grads(false);  // the last frame's state gets no gradient: skip it, not zeros
    segment->rng_state = CpuRngState();
    const variable_list in(inputs.begin(), inputs.end());
    variable_list outputs = segment->run(in);  // Function::apply runs forward without a graph
    ctx->save_for_backward(in);
    ctx->saved_data["segment"] = c10::IValue::make_capsule(segment);
    return outputs;
  }

  static variable_list backward(AutogradContext* ctx, variable_list grad_outputs) {
    auto segment = c10::static_intrusive_pointer_cast<FrameSegment>(ctx->saved_data["segment"].toCapsule());
    variable_list inputs;
    for (const torch::Tensor& t : ctx->get_saved_variables())
      inputs.push_back(t.defined() ? t.detach().requires_grad_(t.requires_grad()) : t);
    std::vector<torch::Tensor> buffers;
    for (const torch::Tensor& b : segment->model->buffers()) buffers.push_back(b.clone());
    const torch::Tensor rng_now = CpuRngState();
    SetCpuRngState(segment->rng_state);
    variable_list outputs;
    {
      torch::AutoGradMode grad(true);
      outputs = segment->run(inputs);
    }
    SetCpuRngState(rng_now);
    variable_list roots, grads;
    for (size_t i = 0; i < outputs.size() && i < grad_outputs.size(); ++i) {
      if (!grad_outputs[i].defined() || !outputs[i].requires_grad()) continue;
      roots.push_back(outputs[i]);
      grads.push_back(grad_outputs[i]);
    }
    // Accumulates into the parameters' .grad (as the plain backward does) and into the inputs' .grad.
    if (!roots.empty()) torch::autograd::backward(roots, grads);
    {
      // After the backward: BatchNorm's backward reads the statistics it saved, and an in-place write before
      // it would fail autograd's version check.
      torch::NoGradGuard no_grad;
      size_t i = 0;
      for (torch::Tensor& b : segment->model->buffers()) b.copy_(buffers[i++]);
    }
    variable_list result = {torch::Tensor()};  // the segment is no tensor
    for (const torch::Tensor& in : inputs) result.push_back(in.defined() && in.requires_grad() ? in.grad() : torch::Tensor());
    return result;
  }
};

void Record(ClipStepResult& r, const FrameResult& f, const torch::Tensor& gt_m, const DepthPlanes& planes, bool fused,
            bool diagnose) {
  const auto start = Clock::now();
  for (const auto& [k, v] : f.terms.values) r.terms[k] += v;
  r.frame_terms.push_back(f.terms.values);
  r.fused.push_back(fused);
  if (diagnose) r.diagnostics.push_back(DiagnoseFrame(f.out, gt_m, planes));
  r.phase_ms["diagnostics"] += MsSince(start);
}

}  // namespace

ClipStepResult ForwardBackwardClip(DepthVideoModelImpl& model, RayFusionLossImpl& loss, const DepthPlanes& planes,
                                   const std::vector<StepInput>& frames, const std::vector<torch::Tensor>& gt_m,
                                   const ClipStepOptions& options, bool diagnose) {
  RAYFUSION_CHECK(!frames.empty() && frames.size() == gt_m.size(), "a training clip needs frames and one ground truth ",
                  "per frame (", frames.size(), " frames, ", gt_m.size(), " ground truths)");
  ClipStepResult r;
  FusionState state;
  torch::Tensor total;
  const bool recompute = !options.detach_state && options.recompute == Recompute::kFrame && frames.size() > 1;
  // Makes every recomputed frame part of the graph, the first one (which has no state) included.
  const torch::Tensor anchor = recompute ? torch::zeros({}, torch::requires_grad()) : torch::Tensor();
  for (size_t t = 0; t < frames.size(); ++t) {
    const bool fused = state.defined();
    if (!recompute) {
      const FrameResult f = RunFrame(model, loss, frames[t], gt_m[t], state, options.has_refinement, &r.phase_ms);
      Record(r, f, gt_m[t], planes, fused, diagnose);
      state = f.out.state;
      if (!options.accumulate_samples) state.samples = torch::Tensor();
      if (options.detach_state) {
        // No gradient crosses frames: back-propagate this frame now and free its graph.
        const auto start = Clock::now();
        f.terms.total.backward();
        r.phase_ms["backward"] += MsSince(start);
        if (state.volume.defined()) state.volume = state.volume.detach();
      } else {
        total = total.defined() ? total + f.terms.total : f.terms.total;
      }
      continue;
    }
    auto segment = c10::make_intrusive<FrameSegment>();
    segment->model = &model;
    FusionState next;  // the pose and validity of this frame's state, from its first run
    const FusionState previous = state;
    bool first_run = true;
    segment->run = [&, t, previous, first_run, fused](const variable_list& in) mutable -> variable_list {
      FusionState prev = previous;
      if (in.size() > 1) prev.volume = in[1];
      const FrameResult f = RunFrame(model, loss, frames[t], gt_m[t], prev, options.has_refinement,
                                     first_run ? &r.phase_ms : nullptr);
      if (first_run) {
        Record(r, f, gt_m[t], planes, fused, diagnose);
        next = f.out.state;
        first_run = false;
      }
      variable_list out = {f.terms.total};
      if (f.out.state.volume.defined()) out.push_back(f.out.state.volume);
      return out;
    };
    std::vector<torch::Tensor> inputs = {anchor};
    if (previous.volume.defined()) inputs.push_back(previous.volume);
    const variable_list outputs = RecomputedFrame::apply(segment, at::TensorList(inputs));
    total = total.defined() ? total + outputs[0] : outputs[0];
    state = next;
    state.volume = outputs.size() > 1 ? outputs[1] : torch::Tensor();
    if (!options.accumulate_samples) state.samples = torch::Tensor();
  }
  if (total.defined()) {
    const auto start = Clock::now();
    total.backward();
    r.phase_ms["backward"] += MsSince(start);
  }
  return r;
}

}  // namespace rayfusion
