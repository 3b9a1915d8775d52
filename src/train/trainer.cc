#include "train/trainer.h"

#include <spdlog/spdlog.h>
#include <torch/torch.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <optional>

#include "core/error.h"
#include "core/file_util.h"
#include "core/option_binder.h"
#include "core/system_info.h"
#include "data/batch.h"
#include "data/clip_dataset.h"
#include "data/data_options.h"
#include "data/prefetch_loader.h"
#include "data/sequence_dataset.h"
#include "data/sparse_sampler.h"
#include "eval/metrics_record.h"
#include "eval/sequence_evaluator.h"
#include "models/batch_norm.h"
#include "models/model_registry.h"
#include "train/checkpoint.h"
#include "train/config_tree.h"
#include "train/cpu_rng_state.h"
#include "train/distributed.h"
#include "train/losses.h"
#include "train/lr_schedule.h"
#include "train/step_diagnostics.h"
#include "train/train_loop.h"
#include "train/weight_average.h"

namespace rayfusion {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
using nlohmann::json;

void TrainerOptions::Bind(OptionBinder& b) {
  b.Int("train.epochs", &epochs, "passes over the training clips", 1, 1000000);
  b.Int("train.max_steps", &max_steps, "stop after this many optimiser steps (0 = run all epochs)", 0, kUnbounded);
  b.Real("train.max_time_s", &max_time_s, "stop (with a checkpoint) after this wall time in seconds (0 = no limit)", 0.0, kUnbounded);
  b.Real("train.weight_decay", &weight_decay, "AdamW weight decay (paper: 1e-4)", 0.0, 10.0);
  schedule.Bind(b);
  b.Real("train.ema_decay", &ema_decay,
         "keep an exponential moving average of the weights with this decay per step (0 = off; 0.995 averages "
         "about the last 200 steps); saved in checkpoints as their averaged weights, which validation, best.pt "
         "and eval.weights=averaged use (README Real data: 32.4 -> 28.4 mm on the held-out frames of one run)",
         0.0, 0.99999);
  b.Real("train.grad_clip_norm", &grad_clip_norm, "clip the global gradient norm to this value (0 = off)", 0.0, kUnbounded);
  clip_step.Bind(b);
  b.Int("train.log_every_steps", &log_every_steps, "steps between progress lines / JSONL log records", 1, kUnbounded);
  b.Int("train.val_every_steps", &val_every_steps, "steps between validations (0 = only at the end)", 0, kUnbounded);
  b.Int("train.val_max_frames", &val_max_frames, "frames evaluated per validation (0 = whole split)", 0, kUnbounded);
  b.Int("train.checkpoint_every_steps", &checkpoint_every_steps, "steps between periodic checkpoints", 1, kUnbounded);
}

Config LoadRunConfig(const std::string& run_dir, const std::vector<std::string>& overrides) {
  const fs::path path = fs::path(run_dir) / "config.yaml";
  RAYFUSION_CHECK(fs::exists(path), "cannot resume ", run_dir, ": ", path.string(), " does not exist (not a run folder?)");
  return LoadConfig(path.string(), overrides);
}

namespace {

// One optimiser step of the trainer: the next clip batch forward/backward (ForwardBackwardClip), the
// gradients and loss terms averaged over the ranks with the hooks' stop vote, then the update.
struct ClipTrainStep {
  PrefetchLoader& loader;
  DepthVideoModelImpl& model;
  torch::optim::Optimizer& optimizer;
  RayFusionLossImpl& loss;
  const DepthPlanes& planes;
  const ClipStepOptions& clip_options;
  torch::Device device;
  DistributedContext& dist;
  const LrSchedule& schedule;
  WeightAverage* average;
  double grad_clip_norm;
  double max_time_s;
  TrainLoop* loop;

  bool operator()(TrainLoopState& s) {
    const auto wait_start = Clock::now();
    std::optional<ClipBatch> batch = loader.Next();
    if (!batch) return false;
    s.loader_wait_s = std::chrono::duration<double>(Clock::now() - wait_start).count();
    s.frames_per_clip = static_cast<int64_t>(batch->size());
    model.train();
    optimizer.zero_grad();
    std::vector<StepInput> frames;
    std::vector<torch::Tensor> gts;
    for (const FrameBatch& frame_batch : *batch) {
      const FrameBatch on_device = ToDevice(frame_batch, device);
      RAYFUSION_CHECK(on_device.gt_depth_m.defined(), "training frame ", frame_batch.frame_ids.at(0),
                      " of sequence ", frame_batch.sequence_ids.at(0), " has no ground truth");
      frames.push_back(ToStepInput(on_device));
      gts.push_back(on_device.gt_depth_m);
    }
    const ClipStepResult clip_step = ForwardBackwardClip(model, loss, planes, frames, gts, clip_options, s.log_this_step);
    s.phase_ms = clip_step.phase_ms;
    Clock::time_point phase_start;  // set where each timed phase begins
    const auto end_phase = [&](const char* name) {
      const auto now = Clock::now();
      s.phase_ms[name] += std::chrono::duration<double, std::milli>(now - phase_start).count();
      phase_start = now;
    };
    s.terms = clip_step.terms;
    s.per_frame = json::array();  // diagnostics of each frame of the clip, on logged steps
    for (size_t t = 0; t < clip_step.diagnostics.size(); ++t) {
      const FrameDiagnostics& d = clip_step.diagnostics[t];
      json frame = {{"fused", static_cast<bool>(clip_step.fused[t])}, {"plane_entropy", d.plane_entropy},
                    {"coarse_mae_m", d.coarse_mae_m}, {"refined_mae_m", d.refined_mae_m},
                    {"floor_share", d.floor_share}, {"far_from_coarse_share", d.far_from_coarse_share}};
      for (const auto& [k, v] : clip_step.frame_terms[t]) frame[k] = v;
      s.per_frame.push_back(frame);
    }
    phase_start = Clock::now();
    s.grad_norms = s.log_this_step ? GradientNormsPerStage(model) : std::map<std::string, double>{};
    end_phase("grad_norms");
    s.elapsed_s = s.clock.ElapsedS();
    // The loss terms and this rank's stop vote (out of time) travel with the gradients: every rank logs the
    // global-batch loss, and all stop on the same step (one rank's clock running out stops all).
    std::vector<double> scalars;
    for (const auto& [k, v] : s.terms) scalars.push_back(v);
    scalars.push_back(loop->StopVote(s) ? 1.0 : 0.0);
    phase_start = Clock::now();
    scalars = dist.AllReduceGradients(model, scalars);
    end_phase("all_reduce");
    size_t next_scalar = 0;
    for (auto& [k, v] : s.terms) v = scalars[next_scalar++];
    s.stop_voted = scalars.back() > 0;
    loop->AfterBackward(s);
    phase_start = Clock::now();
    if (grad_clip_norm > 0) torch::nn::utils::clip_grad_norm_(model.parameters(), grad_clip_norm);
    end_phase("grad_clip");
    // The share of the budget done decides a cosine rate; every rank computes it from the same step (the
    // time share may differ by a rank's clock: harmless, the rates then differ by far less than a step's).
    TrainingProgress& progress = s.progress;
    const double fraction_done = std::max(static_cast<double>(progress.step) / std::max<int64_t>(s.planned_steps, 1),
                                          max_time_s > 0 ? s.elapsed_s / max_time_s : 0.0);
    progress.lr = schedule.Apply(optimizer, {progress.epoch, progress.step, fraction_done});
    optimizer.step();
    end_phase("optimizer");
    ++progress.step;
    if (average) average->Update(model, progress.step);
    end_phase("weight_average");
    ++progress.batch_in_epoch;
    return true;
  }
};

// After the last step of a distributed run: identical updates keep the ranks' weights bit-identical; a
// difference means a rank diverged. Unsynchronised BatchNorm statistics legitimately differ (rank 0's are the
// ones saved).
class DistributedCheckHook : public TrainHook {
 public:
  DistributedCheckHook(DistributedContext* dist, torch::nn::Module* model, JsonlLog* log, bool sync_batchnorm)
      : dist_(dist), model_(model), log_(log), sync_batchnorm_(sync_batchnorm) {}
  void AfterTrain(TrainLoopState& s) override {
    if (dist_->world_size() == 1) return;
    const double difference = dist_->MaxDifferenceFromMain(*model_, /*include_buffers=*/sync_batchnorm_);
    if (difference != 0.0)
      spdlog::warn("distributed: the ranks' weights differ from rank 0's by up to {} after step {}", difference,
                   s.progress.step);
    if (dist_->is_main())
      log_->Write({{"type", "distributed"}, {"step", s.progress.step}, {"world_size", dist_->world_size()},
                   {"sync_batchnorm", sync_batchnorm_}, {"max_weight_difference", difference}});
  }

 private:
  DistributedContext* dist_;
  torch::nn::Module* model_;
  JsonlLog* log_;
  bool sync_batchnorm_;
};

// A second instance of the model for the weight average, built with the RNG state put back, so that the
// data order and sampling do not depend on whether it is kept.
std::shared_ptr<DepthVideoModelImpl> BuildAveragedModel(const Config& cfg, const torch::Device& device) {
  const torch::Tensor rng = CpuRngState();
  std::shared_ptr<DepthVideoModelImpl> averaged = BuildModel(cfg);  // draws initial weights (then overwritten)
  SetCpuRngState(rng);
  averaged->to(device);
  return averaged;
}

}  // namespace

Trainer::Trainer(Config cfg, std::string run_dir, bool resume, DistributedContext* distributed)
    : cfg_(std::move(cfg)), run_dir_(std::move(run_dir)), resume_(resume), distributed_(distributed) {}

TrainSummary Trainer::Run() {
  const TrainerOptions opt = ReadOptions<TrainerOptions>(cfg_);
  const SystemOptions system_options = ReadOptions<SystemOptions>(cfg_);
  const fs::path run(run_dir_);
  const fs::path ckpt_dir = run / "checkpoints";
  const fs::path last_path = ckpt_dir / "last.pt";
  const fs::path best_path = ckpt_dir / "best.pt";
  // A single process is a world of one: every collective below is then a no-op.
  std::unique_ptr<DistributedContext> single;
  if (distributed_ == nullptr) single = std::make_unique<DistributedContext>(DistributedOptions{});
  DistributedContext& dist = distributed_ != nullptr ? *distributed_ : *single;
  const bool is_main = dist.is_main();
  if (!resume_) {
    RAYFUSION_CHECK(!fs::exists(last_path), run_dir_, " already holds a run (", last_path.string(),
                    "); use --resume ", run_dir_, " to continue it or choose another --output");
  }
  if (is_main) {
    EnsureDirectory(ckpt_dir);
    cfg_.Save((run / "config.yaml").string());
  }
  const std::string config_yaml = cfg_.ToYaml(false);

  // Data.
  auto train_data = BuildDataset(cfg_, Split::kTrain);
  const DataOptions data = ReadOptions<DataOptions>(cfg_);
  RAYFUSION_CHECK(train_data->NumSequences() > 0 && train_data->TotalFrames() > 0, "data.root '", data.root,
                  "' has no training frames for data.name '", data.name, "' (split '", data.train_split, "')");
  for (const auto& note : train_data->Notes()) spdlog::info("train data: {}", note);
  ClipDataset clips(*train_data, SparseSampler(SparseSamplerOptions::FromConfig(cfg_, false)), ReadOptions<ClipOptions>(cfg_));
  RAYFUSION_CHECK(clips.NumClips() > 0, "no training clip of data.clip.length = ", clips.options().length,
                  " frames fits in the training sequences (the longest has fewer frames)");
  PrefetchLoaderOptions loader_options = ReadOptions<PrefetchLoaderOptions>(cfg_);
  // train.batch_size is the global batch: each rank takes its share, so N ranks train like one process.
  const int64_t global_batch = loader_options.batch_size;
  RAYFUSION_CHECK(global_batch <= clips.NumClips(), "train.batch_size = ", global_batch,
                  " does not fit: the training set has only ", clips.NumClips(), " clips");
  RAYFUSION_CHECK(global_batch % dist.world_size() == 0, "train.batch_size = ", global_batch,
                  " (the global batch) does not divide over ", dist.world_size(), " ranks: use a multiple of ",
                  dist.world_size());
  loader_options.batch_size = global_batch / dist.world_size();
  loader_options.rank = dist.rank();
  loader_options.world_size = dist.world_size();
  PrefetchLoader loader(clips, loader_options);

  std::unique_ptr<SequenceDataset> val_data;
  try {
    val_data = BuildDataset(cfg_, Split::kVal);
    if (val_data->TotalFrames() == 0) val_data.reset();
  } catch (const Error& e) {
    spdlog::warn("no validation split ({}); validation disabled", e.what());
  }
  const SparseSampler val_sampler(SparseSamplerOptions::FromConfig(cfg_, true));
  EvaluationOptions val_options = ReadOptions<EvaluationOptions>(cfg_);
  val_options.max_frames_total = opt.val_max_frames;

  // Model, optimiser, loss.
  const torch::Device device(system_options.device == "cuda" ? torch::kCUDA : torch::kCPU);
  // Seed right before building so that initial weights depend on system.seed alone.
  torch::manual_seed(system_options.seed);
  DepthVideoModel model = BuildModel(cfg_);
  model->to(device);
  const auto counts = model->ParameterCounts();
  const bool has_refinement = counts.count("refinement") && counts.at("refinement") > 0;
  torch::optim::AdamW optimizer(model->parameters(), torch::optim::AdamWOptions(opt.schedule.base_lr).weight_decay(opt.weight_decay));
  const LrSchedule schedule(opt.schedule);
  const DepthPlanes planes = DepthPlanes::FromConfig(cfg_);
  RayFusionLoss loss(planes, ReadOptions<LossWeights>(cfg_));
  ClipStepOptions clip_options = opt.clip_step;
  clip_options.has_refinement = has_refinement;

  // The weight average lives on rank 0, which validates and writes the checkpoints.
  std::optional<WeightAverage> average;
  std::shared_ptr<DepthVideoModelImpl> averaged_model;
  if (opt.ema_decay > 0 && is_main) {
    averaged_model = BuildAveragedModel(cfg_, device);
    average.emplace(averaged_model, *model, opt.ema_decay);
  }
  // What validation, best.pt and the summary judge: the averaged weights where they are kept.
  DepthVideoModelImpl& judged = averaged_model ? *averaged_model : *model;

  TrainLoopState state;
  TrainingProgress& progress = state.progress;
  JsonlLog log(run / "log.jsonl");
  if (resume_) {
    RAYFUSION_CHECK(fs::exists(last_path), "cannot resume: ", last_path.string(), " does not exist");
    const CheckpointInfo info = LoadCheckpoint(last_path.string(), *model, &optimizer, /*restore_rng=*/true);
    progress = info.progress;
    if (average && !LoadAveragedWeights(last_path.string(), average->averaged())) {
      spdlog::warn("{} holds no averaged weights (trained without train.ema_decay): the average starts from its "
                   "trained weights", last_path.string());
      average->CopyFrom(*model);
    }
    if (is_main) log.TruncateAfter(progress.step);
    spdlog::info("resumed {} at epoch {}, step {} (batch {} of the epoch)", last_path.string(), progress.epoch,
                 progress.step, progress.batch_in_epoch);
  }
  // What the readers left out or fell back on (skipped frames and why), kept with the run, not only in the
  // console; a resumed run logs its own (the data may have changed).
  if (is_main) {
    std::vector<std::string> train_notes = train_data->Notes();
    train_notes.insert(train_notes.end(), clips.notes().begin(), clips.notes().end());  // sequences without GT
    log.Write({{"type", "data_notes"}, {"step", progress.step}, {"train", train_notes},
               {"val", val_data ? val_data->Notes() : std::vector<std::string>{}}});
  }
  // Same starting weights everywhere (the seed already gives them; this makes it a guarantee).
  dist.BroadcastParameters(*model);
  const bool sync_batchnorm = dist.world_size() > 1 && ReadOptions<DistributedOptions>(cfg_).sync_batchnorm;
  std::optional<ScopedBatchNormReducer> batchnorm_scope;
  if (sync_batchnorm) batchnorm_scope.emplace(dist.MakeBatchNormReducer());

  // Batches per epoch of this rank (the loader plans an epoch only when it starts): whole rank-sized
  // batches (or all of them), dealt round-robin, the remainder that does not divide over the ranks skipped.
  const int64_t per_rank = loader_options.batch_size;
  state.batches_per_epoch = (loader_options.drop_last ? clips.NumClips() / per_rank
                                                      : (clips.NumClips() + per_rank - 1) / per_rank) /
                            dist.world_size();
  state.epochs = opt.epochs;
  state.planned_steps = opt.max_steps > 0 ? std::min(opt.max_steps, opt.epochs * state.batches_per_epoch)
                                          : opt.epochs * state.batches_per_epoch;
  state.start_step = progress.step;
  state.clips_per_step = global_batch;
  state.resumed = resume_;

  // The hooks, in the order they run at each point of the loop (train_loop.h).
  const CheckpointSaver save = [&](const fs::path& path, TrainLoopState& s) {
    s.progress.elapsed_s = s.clock.ElapsedS();
    SaveCheckpoint(path.string(), *model, model->Name(), &optimizer, s.progress, config_yaml,
                   average ? &average->averaged() : nullptr);
  };
  std::function<EvaluationResult()> evaluate;
  if (val_data) evaluate = [&] { return EvaluateModel(judged, *val_data, val_sampler, val_options); };
  DistributedCheckHook distributed_check(&dist, model.get(), &log, sync_batchnorm);
  LogHook log_hook(&log, is_main, opt.log_every_steps, has_refinement, opt.max_time_s);
  BestCheckpointHook best(save, best_path);
  ValidationHook validation(&dist, &log, evaluate, {opt.val_every_steps, val_options.metric, average ? "averaged" : "trained"},
                            {&best});
  PeriodicCheckpointHook checkpoints(&dist, save, ckpt_dir, opt.checkpoint_every_steps);
  LimitHook limits(opt.max_steps, opt.max_time_s);
  FiniteLossHook finite_loss(last_path);
  TrainLoop loop({&distributed_check, &log_hook, &validation, &checkpoints, &limits, &finite_loss});
  ClipTrainStep step{loader, *model, optimizer, *loss, planes, clip_options, device, dist, schedule,
                     average ? &*average : nullptr, opt.grad_clip_norm, opt.max_time_s, &loop};

  state.clock = TrainClock{progress.elapsed_s, Clock::now()};  // a resumed run's earlier training time counts
  loop.Run(
      state,
      [&](int64_t epoch, int64_t batches_done) {
        loader.StartEpoch(epoch);
        for (int64_t skip = 0; skip < batches_done; ++skip) loader.Next();  // resume mid-epoch
      },
      step);

  TrainSummary summary;
  summary.epochs_completed = state.epochs_completed;
  summary.first_val_mae = state.first_val_mae;
  summary.last_val_mae = state.last_val_mae;
  summary.stopped_early = state.stopped_early;
  summary.last_checkpoint = last_path.string();
  summary.steps = progress.step;
  summary.best_val_mae = progress.best_val_mae;
  spdlog::info("training done: {} steps, last checkpoint {}", progress.step, last_path.string());
  return summary;
}

}  // namespace rayfusion
