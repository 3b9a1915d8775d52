#include "eval/sequence_stepper.h"

#include "core/error.h"
#include "data/batch.h"

namespace rayfusion {

SequenceStepper::SequenceStepper(DepthVideoModelImpl& model, const EvaluationOptions& options)
    : model_(model), options_(options), device_(ModuleDevice(model)) {}

void SequenceStepper::Reset() {
  state_ = FusionState();
  previous_pose_valid_ = false;
  frames_since_reset_ = 0;
}

SteppedFrame SequenceStepper::Step(const Frame& frame, bool first) {
  if (first || (options_.state_reset_every > 0 && frames_since_reset_ == options_.state_reset_every)) Reset();
  ++frames_since_reset_;
  const int64_t pixels = int64_t{frame.rgb.cols} * frame.rgb.rows;
  RAYFUSION_CHECK(pixels <= options_.max_frame_pixels, "sequence '", frame.sequence_id, "' frame ", frame.frame_id,
                  " is ", frame.rgb.cols, "x", frame.rgb.rows, " (", pixels, " pixels), more than eval.max_frame_pixels = ",
                  options_.max_frame_pixels, ": refused before running the model on it (resize the recording with "
                  "data.resize.factor or data.resize.width / height, or raise the limit)");
  FrameBatch batch = ToDevice(MakeFrameBatch({frame}), device_);
  FusionState previous = options_.single_view ? FusionState() : state_;
  SteppedFrame result;
  if (previous.defined()) {
    std::string why;
    if (!frame.has_pose || !previous_pose_valid_) {
      why = "missing pose";
    } else if (const double jump = cv::norm(frame.cam_to_world.t() - previous_pose_.t()); jump > options_.max_pose_jump_m) {
      why = StrCat("pose jump of ", jump, " m > eval.max_pose_jump_m = ", options_.max_pose_jump_m);
    }
    if (!why.empty()) {
      result.note = StrCat("sequence '", frame.sequence_id, "' frame ", frame.frame_id, ": ", why,
                           "; this frame runs single-view");
      previous = FusionState();
    }
  }
  result.output = model_.Step(ToStepInput(batch), previous);
  result.fused = previous.defined();
  state_ = result.output.state;
  previous_pose_ = frame.cam_to_world;
  previous_pose_valid_ = frame.has_pose;
  result.depth_m = options_.coarse_output ? result.output.coarse_depth_m : result.output.depth_m;
  return result;
}

}  // namespace rayfusion
