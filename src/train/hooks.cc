#include "train/hooks.h"

#include <spdlog/spdlog.h>
#include <torch/torch.h>

#include <cmath>
#include <fstream>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/file_util.h"
#include "core/system_info.h"
#include "eval/metrics_record.h"
#include "train/distributed.h"

namespace rayfusion {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
using nlohmann::json;

void JsonlLog::TruncateAfter(int64_t step) {
  if (!fs::exists(path_)) return;
  std::string kept;
  for (const auto& line : ReadLines(path_)) {
    try {
      if (json::parse(line).value("step", int64_t{0}) <= step) kept += line + "\n";
    } catch (const json::exception&) {
      // A line cut by a crash: drop it.
    }
  }
  AtomicWriteFile(path_, kept, Durability::kFsync);
}

void JsonlLog::Write(const json& record) {
  AppendLineDurably(path_, record.dump());  // a line that is written is on the disk
}

namespace {

std::string FormatDuration(double seconds) {
  if (seconds < 0 || !std::isfinite(seconds)) return "?";
  const int64_t s = static_cast<int64_t>(seconds);
  return s >= 3600 ? StrCat(s / 3600, "h", (s % 3600) / 60, "m") : StrCat(s / 60, "m", s % 60, "s");
}

// Each frame of the logged step's clip: whether it was fused, its diagnostics and its loss terms.
json FramesRecord(const TrainLoopState& s) {
  json frames = json::array();
  for (size_t t = 0; t < s.frame_diagnostics.size(); ++t) {
    const FrameDiagnostics& d = s.frame_diagnostics[t];
    json frame = {{"fused", t < s.frame_fused.size() && s.frame_fused[t]}, {"plane_entropy", d.plane_entropy},
                  {"coarse_mae_m", d.coarse_mae_m}, {"refined_mae_m", d.refined_mae_m},
                  {"floor_share", d.floor_share}, {"far_from_coarse_share", d.far_from_coarse_share}};
    if (t < s.frame_terms.size())
      for (const auto& [k, v] : s.frame_terms[t]) frame[k] = v;
    frames.push_back(frame);
  }
  return frames;
}

}  // namespace

void LogHook::BeforeStep(TrainLoopState& s) {
  s.log_this_step = is_main_ && ((s.progress.step + 1) % every_ == 0 || s.progress.step + 1 == s.planned_steps);
}

void LogHook::AfterStep(TrainLoopState& s) {
  // Time the step spent waiting for the loader's next batch, summed since the last logged step: the
  // loader should never make the step wait (its threads prepare clips while the step runs).
  loader_wait_s_ += s.loader_wait_s;
  for (const auto& [phase, ms] : s.phase_ms) phase_ms_[phase] += ms;
  ++steps_since_log_;
  if (!s.log_this_step) return;
  const TrainingProgress& progress = s.progress;
  auto& terms = s.terms;
  const double elapsed = s.elapsed_s;
  const int64_t done_here = progress.step - s.start_step;
  const int64_t frames = done_here * s.clips_per_step * s.frames_per_clip;
  const double steps_per_s = done_here / std::max(elapsed, 1e-9);
  double eta = (s.planned_steps - progress.step) / std::max(steps_per_s, 1e-9);
  if (max_time_s_ > 0) eta = std::min(eta, max_time_s_ - elapsed);
  const double wait_ms = 1000.0 * loader_wait_s_ / std::max<int64_t>(steps_since_log_, 1);
  spdlog::info("step {}/{} epoch {} loss {:.4f} (l1 {:.4f} ce {:.4f}{}) lr {:.2e} {:.2f} frames/s (loader wait "
               "{:.0f} ms/step) ETA {} rss {:.0f} MiB",
               progress.step, s.planned_steps, progress.epoch, terms["total"], terms["l1"], terms["ce"],
               has_refinement_ ? fmt::format(" spn_l1 {:.4f}", terms["spn_l1"]) : "", progress.lr,
               frames / std::max(elapsed, 1e-9), wait_ms, FormatDuration(eta), ResidentMemoryMiB());
  json record = {{"type", "train"}, {"step", progress.step}, {"epoch", progress.epoch}, {"lr", progress.lr},
                 {"frames_per_s", frames / std::max(elapsed, 1e-9)}, {"eta_s", eta}, {"elapsed_s", elapsed},
                 {"loader_wait_ms_per_step", wait_ms}, {"rss_mib", ResidentMemoryMiB()}};
  // Where the steps' time went (ms per step since the last log): what the step function measured.
  json phases = json::object();
  for (const auto& [phase, ms] : phase_ms_) phases[phase] = ms / static_cast<double>(std::max<int64_t>(steps_since_log_, 1));
  record["phase_ms_per_step"] = phases;
  loader_wait_s_ = 0.0;
  phase_ms_.clear();
  steps_since_log_ = 0;
  for (const auto& [k, v] : terms) record[k == "total" ? "loss" : k] = v;
  record["frames"] = FramesRecord(s);
  record["grad_norm"] = s.grad_norms;
  log_->Write(record);
}

void BestCheckpointHook::OnValidation(TrainLoopState& s, const ValidationScore& score) {
  if (score.frames > 0 && (s.progress.best_val_mae < 0 || score.mae < s.progress.best_val_mae)) {
    s.progress.best_val_mae = score.mae;
    save_(best_path_, s);
  }
}

void ValidationHook::BeforeTrain(TrainLoopState& s) {
  // The starting point of the curve.
  if (!s.resumed && options_.every_steps > 0) dist_->MainOnly([&] { Validate(s); }, "validation");
}

void ValidationHook::AfterStep(TrainLoopState& s) {
  // Before the periodic checkpoint of the step, so that it records the best MAE including this step.
  if (options_.every_steps > 0 && s.progress.step % options_.every_steps == 0)
    dist_->MainOnly([&] { Validate(s); }, "validation");
}

void ValidationHook::AfterTrain(TrainLoopState& s) {
  dist_->MainOnly(
      [&] {
        if (options_.every_steps == 0 || s.progress.step % options_.every_steps != 0) Validate(s);
      },
      "final validation");
}

void ValidationHook::Validate(TrainLoopState& s) {
  if (!evaluate_) return;
  const auto start = Clock::now();
  const EvaluationResult r = evaluate_();
  json record = MetricsRecordToJson(MakeMetricsRecord(r, options_.metric), MetricsLayout::kValidation);
  record["type"] = "val";
  record["weights"] = options_.weights;
  record["step"] = s.progress.step;
  record["epoch"] = s.progress.epoch;
  record["seconds"] = std::chrono::duration<double>(Clock::now() - start).count();
  log_->Write(record);
  spdlog::info("val step {}: MAE {:.4f} RMSE {:.4f} {} over {} frames", s.progress.step, r.mean.mae, r.mean.rmse,
               options_.metric.DistanceUnit(), r.frames);
  if (s.first_val_mae < 0) s.first_val_mae = r.mean.mae;
  s.last_val_mae = r.mean.mae;
  s.last_val_step = s.progress.step;
  for (ValidationObserver* o : observers_) o->OnValidation(s, {r.mean.mae, r.frames});
}

void PeriodicCheckpointHook::AfterStep(TrainLoopState& s) {
  // The other ranks go on to the next step and wait for rank 0 in its gradient all-reduce.
  if (dist_->is_main() && s.progress.step % every_ == 0) Save(s);
}

void PeriodicCheckpointHook::AfterTrain(TrainLoopState& s) {
  dist_->MainOnly([&] { Save(s); }, "final checkpoint");
}

void PeriodicCheckpointHook::Save(TrainLoopState& s) {
  const fs::path last = LastPath();
  save_(last, s);
  const fs::path snap = dir_ / StrCat("step_", s.progress.step, ".pt");
  AtomicCopyFile(last, snap, Durability::kFsync);  // never a partial snapshot under its final name
  snapshots_.push_back(snap);
  while (snapshots_.size() > 2) {
    fs::remove(snapshots_.front());
    snapshots_.erase(snapshots_.begin());
  }
  s.last_checkpoint = last.string();
}

void LimitHook::BeforeTrain(TrainLoopState& s) {
  // The checkpoint's own training time, the same on every rank (a rank's clock would not be): every rank
  // takes the same decision.
  const bool out_of_steps = max_steps_ > 0 && s.progress.step >= max_steps_;
  const bool out_of_time = max_time_s_ > 0 && s.clock.before_s >= max_time_s_;
  if (out_of_steps || out_of_time) {
    s.stop = true;
    s.stop_reason = out_of_steps ? "train.max_steps" : "train.max_time_s";
  }
}

bool LimitHook::StopVote(const TrainLoopState& s) const { return max_time_s_ > 0 && s.elapsed_s >= max_time_s_; }

void LimitHook::AfterStep(TrainLoopState& s) {
  const bool out_of_steps = max_steps_ > 0 && s.progress.step >= max_steps_;
  if (out_of_steps || s.stop_voted) {
    s.stop = true;
    s.stop_reason = out_of_steps ? "train.max_steps" : "train.max_time_s";
  }
}

void CheckFiniteLoss(double loss, int64_t step, int64_t epoch, const std::string& last_checkpoint) {
  if (std::isfinite(loss)) return;
  Fail("loss is not finite (", loss, ") at step ", step, " (epoch ", epoch, "); stopping. The last good checkpoint is ",
       fs::exists(last_checkpoint) ? last_checkpoint : std::string("none (no checkpoint written yet)"),
       "; resume from it with a lower train.lr or with train.grad_clip_norm set.");
}

void FiniteLossHook::AfterBackward(TrainLoopState& s) {
  CheckFiniteLoss(s.terms["total"], s.progress.step + 1, s.progress.epoch, last_checkpoint_.string());
}

void DistributedCheckHook::AfterTrain(TrainLoopState& s) {
  if (dist_->world_size() == 1) return;
  const double difference = dist_->MaxDifferenceFromMain(*model_, /*include_buffers=*/sync_batchnorm_);
  if (difference != 0.0)
    spdlog::warn("distributed: the ranks' weights differ from rank 0's by up to {} after step {}", difference,
                 s.progress.step);
  if (dist_->is_main())
    log_->Write({{"type", "distributed"}, {"step", s.progress.step}, {"world_size", dist_->world_size()},
                 {"sync_batchnorm", sync_batchnorm_}, {"max_weight_difference", difference}});
}

}  // namespace rayfusion
