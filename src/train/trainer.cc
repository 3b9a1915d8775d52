#include "train/trainer.h"

#include <spdlog/spdlog.h>
#include <torch/torch.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <optional>

#include "config/config_tree.h"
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
#include "train/clip_step.h"
#include "train/cpu_rng_state.h"
#include "train/distributed.h"
#include "train/hooks.h"
#include "train/losses.h"
#include "train/lr_schedule.h"
#include "train/step_diagnostics.h"
#include "train/train_loop.h"
#include "train/weight_average.h"

namespace rayfusion {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
using nlohmann::json;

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
    s.frame_terms = clip_step.frame_terms;  // the log hook formats them on logged steps
    s.frame_fused = clip_step.fused;
    s.frame_diagnostics = clip_step.diagnostics;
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

// A second instance of the model for the weight average, built with the RNG state put back, so that the
// data order and sampling do not depend on whether it is kept.
std::shared_ptr<DepthVideoModelImpl> BuildAveragedModel(const Config& cfg, const torch::Device& device) {
  const torch::Tensor rng = CpuRngState();
  std::shared_ptr<DepthVideoModelImpl> averaged = BuildModel(cfg);  // draws initial weights (then overwritten)
  SetCpuRngState(rng);
  averaged->to(device);
  return averaged;
}

// What one run holds, built by the named steps of Trainer::Run in order.
struct TrainingData {
  std::unique_ptr<SequenceDataset> train;
  std::unique_ptr<ClipDataset> clips;
  int64_t global_batch = 0;             // train.batch_size, over all ranks
  PrefetchLoaderOptions loader_options;  // this rank's share of it
  std::unique_ptr<PrefetchLoader> loader;
  std::unique_ptr<SequenceDataset> val;  // null: no validation
  std::unique_ptr<SparseSampler> val_sampler;
  EvaluationOptions val_options;
};

struct Optimisation {
  torch::Device device{torch::kCPU};
  DepthVideoModel model{nullptr};
  bool has_refinement = false;
  std::unique_ptr<torch::optim::AdamW> optimizer;
  std::unique_ptr<LrSchedule> schedule;
  std::unique_ptr<DepthPlanes> planes;
  RayFusionLoss loss{nullptr};
  ClipStepOptions clip_options;
  // The weight average lives on rank 0, which validates and writes the checkpoints.
  std::shared_ptr<DepthVideoModelImpl> averaged_model;
  std::optional<WeightAverage> average;
  // What validation, best.pt and the summary judge: the averaged weights where they are kept.
  DepthVideoModelImpl& Judged() { return averaged_model ? *averaged_model : *model; }
};

struct Hooks {
  std::unique_ptr<DistributedCheckHook> distributed_check;
  std::unique_ptr<LogHook> log;
  std::unique_ptr<BestCheckpointHook> best;
  std::unique_ptr<ValidationHook> validation;
  std::unique_ptr<PeriodicCheckpointHook> checkpoints;
  std::unique_ptr<LimitHook> limits;
  std::unique_ptr<FiniteLossHook> finite_loss;
  std::unique_ptr<TrainLoop> loop;
};

// The training clips, this rank's loader over them, and the validation split.
TrainingData BuildData(const Config& cfg, const TrainerOptions& opt, const DistributedContext& dist) {
  TrainingData d;
  d.train = BuildDataset(cfg, Split::kTrain);
  const DataOptions data = ReadOptions<DataOptions>(cfg);
  RAYFUSION_CHECK(d.train->NumSequences() > 0 && d.train->TotalFrames() > 0, "data.root '", data.root,
                  "' has no training frames for data.name '", data.name, "' (split '", data.train_split, "')");
  for (const auto& note : d.train->Notes()) spdlog::info("train data: {}", note);
  d.clips = std::make_unique<ClipDataset>(*d.train, SparseSampler(SparseSamplerOptions::FromConfig(cfg, false)),
                                          ReadOptions<ClipOptions>(cfg));
  RAYFUSION_CHECK(d.clips->NumClips() > 0, "no training clip of data.clip.length = ", d.clips->options().length,
                  " frames fits in the training sequences (the longest has fewer frames)");
  d.loader_options = ReadOptions<PrefetchLoaderOptions>(cfg);
  // train.batch_size is the global batch: each rank takes its share, so N ranks train like one process.
  d.global_batch = d.loader_options.batch_size;
  RAYFUSION_CHECK(d.global_batch <= d.clips->NumClips(), "train.batch_size = ", d.global_batch,
                  " does not fit: the training set has only ", d.clips->NumClips(), " clips");
  RAYFUSION_CHECK(d.global_batch % dist.world_size() == 0, "train.batch_size = ", d.global_batch,
                  " (the global batch) does not divide over ", dist.world_size(), " ranks: use a multiple of ",
                  dist.world_size());
  d.loader_options.batch_size = d.global_batch / dist.world_size();
  d.loader_options.rank = dist.rank();
  d.loader_options.world_size = dist.world_size();
  d.loader = std::make_unique<PrefetchLoader>(*d.clips, d.loader_options);

  try {
    d.val = BuildDataset(cfg, Split::kVal);
    if (d.val->TotalFrames() == 0) d.val.reset();
  } catch (const Error& e) {
    spdlog::warn("no validation split ({}); validation disabled", e.what());
  }
  d.val_sampler = std::make_unique<SparseSampler>(SparseSamplerOptions::FromConfig(cfg, true));
  d.val_options = ReadOptions<EvaluationOptions>(cfg);
  d.val_options.max_frames_total = opt.val_max_frames;
  return d;
}

// The model (seeded), AdamW and its schedule, the loss, and the weight average on rank 0.
Optimisation BuildOptimisation(const Config& cfg, const TrainerOptions& opt, bool is_main) {
  Optimisation o;
  const SystemOptions system_options = ReadOptions<SystemOptions>(cfg);
  o.device = torch::Device(system_options.device == "cuda" ? torch::kCUDA : torch::kCPU);
  // Seed right before building so that initial weights depend on system.seed alone.
  torch::manual_seed(system_options.seed);
  o.model = BuildModel(cfg);
  o.model->to(o.device);
  const auto counts = o.model->ParameterCounts();
  o.has_refinement = counts.count("refinement") && counts.at("refinement") > 0;
  o.optimizer = std::make_unique<torch::optim::AdamW>(
      o.model->parameters(), torch::optim::AdamWOptions(opt.schedule.base_lr).weight_decay(opt.weight_decay));
  o.schedule = std::make_unique<LrSchedule>(opt.schedule);
  o.planes = std::make_unique<DepthPlanes>(DepthPlanes::FromConfig(cfg));
  o.loss = RayFusionLoss(*o.planes, ReadOptions<LossWeights>(cfg));
  o.clip_options = opt.clip_step;
  o.clip_options.has_refinement = o.has_refinement;
  if (opt.ema_decay > 0 && is_main) {
    o.averaged_model = BuildAveragedModel(cfg, o.device);
    o.average.emplace(o.averaged_model, *o.model, opt.ema_decay);
  }
  return o;
}

// Continues from last.pt (Run calls it only when the file exists): weights, optimiser, RNG, progress and the
// average; the log loses the steps after it.
void Resume(const fs::path& last_path, Optimisation& o, JsonlLog& log, bool is_main, TrainingProgress& progress) {
  const CheckpointInfo info = LoadCheckpoint(last_path.string(), *o.model, o.optimizer.get(), /*restore_rng=*/true);
  progress = info.progress;
  if (o.average && !LoadAveragedWeights(last_path.string(), o.average->averaged())) {
    spdlog::warn("{} holds no averaged weights (trained without train.ema_decay): the average starts from its "
                 "trained weights", last_path.string());
    o.average->CopyFrom(*o.model);
  }
  if (is_main) log.TruncateAfter(progress.step);
  spdlog::info("resumed {} at epoch {}, step {} (batch {} of the epoch)", last_path.string(), progress.epoch,
               progress.step, progress.batch_in_epoch);
}

// The hooks, in the order they run at each point of the loop (train/train_loop.h), and the loop.
Hooks BuildHooks(const TrainerOptions& opt, DistributedContext& dist, const fs::path& ckpt_dir, JsonlLog& log,
                 const CheckpointSaver& save, std::function<EvaluationResult()> evaluate, bool averaged,
                 const MetricOptions& metric, torch::nn::Module& model, bool sync_batchnorm, bool has_refinement) {
  Hooks h;
  h.distributed_check = std::make_unique<DistributedCheckHook>(&dist, &model, &log, sync_batchnorm);
  h.log = std::make_unique<LogHook>(&log, dist.is_main(), opt.log_every_steps, has_refinement, opt.max_time_s);
  h.best = std::make_unique<BestCheckpointHook>(save, ckpt_dir / "best.pt");
  h.validation = std::make_unique<ValidationHook>(
      &dist, &log, std::move(evaluate),
      ValidationHook::Options{opt.val_every_steps, metric, averaged ? "averaged" : "trained"},
      std::vector<ValidationObserver*>{h.best.get()});
  h.checkpoints = std::make_unique<PeriodicCheckpointHook>(&dist, save, ckpt_dir, opt.checkpoint_every_steps);
  h.limits = std::make_unique<LimitHook>(opt.max_steps, opt.max_time_s);
  h.finite_loss = std::make_unique<FiniteLossHook>(ckpt_dir / "last.pt");
  h.loop = std::make_unique<TrainLoop>(std::vector<TrainHook*>{h.distributed_check.get(), h.log.get(),
                                                               h.validation.get(), h.checkpoints.get(),
                                                               h.limits.get(), h.finite_loss.get()});
  return h;
}

// Steps per epoch and in all, as this rank sees them (the loader plans an epoch only when it starts): whole
// rank-sized batches (or all of them), dealt round-robin, the remainder that does not divide over the ranks
// skipped.
void PlanSteps(const TrainerOptions& opt, const TrainingData& d, const DistributedContext& dist, TrainLoopState& s) {
  const int64_t per_rank = d.loader_options.batch_size;
  const int64_t clips = d.clips->NumClips();
  s.batches_per_epoch =
      (d.loader_options.drop_last ? clips / per_rank : (clips + per_rank - 1) / per_rank) / dist.world_size();
  s.epochs = opt.epochs;
  s.planned_steps = opt.max_steps > 0 ? std::min(opt.max_steps, opt.epochs * s.batches_per_epoch)
                                      : opt.epochs * s.batches_per_epoch;
  s.start_step = s.progress.step;
  s.clips_per_step = d.global_batch;
}

// Refuses to train over an existing run unless resuming; rank 0 creates the folder and writes config.yaml.
// Returns whether there is a checkpoint to resume from: killed before its first checkpoint was written, a
// run resumes from the start (its log begins again).
bool PrepareRunFolder(const Config& cfg, const fs::path& run, bool resume, bool is_main) {
  const fs::path ckpt_dir = run / "checkpoints";
  const fs::path last_path = ckpt_dir / "last.pt";
  if (!resume) {
    RAYFUSION_CHECK(!fs::exists(last_path), run.string(), " already holds a run (", last_path.string(),
                    "); use --resume ", run.string(), " to continue it or choose another --output");
  }
  if (is_main) {
    EnsureDirectory(ckpt_dir);
    cfg.Save((run / "config.yaml").string());
  }
  const bool resuming = resume && fs::exists(last_path);
  if (resume && !resuming) {
    spdlog::warn("{}: no checkpoint was written yet ({} is missing): training starts from step 0", run.string(),
                 last_path.string());
    if (is_main) fs::remove(run / "log.jsonl");
  }
  return resuming;
}

// What the readers left out or fell back on (skipped frames and why), kept with the run, not only in the
// console; a resumed run logs its own (the data may have changed).
void LogDataNotes(const TrainingData& data, int64_t step, JsonlLog& log) {
  std::vector<std::string> train_notes = data.train->Notes();
  train_notes.insert(train_notes.end(), data.clips->notes().begin(), data.clips->notes().end());  // no GT
  log.Write({{"type", "data_notes"}, {"step", step}, {"train", train_notes},
             {"val", data.val ? data.val->Notes() : std::vector<std::string>{}}});
}

TrainSummary Summarise(const TrainLoopState& state, const fs::path& last_path) {
  TrainSummary summary;
  summary.epochs_completed = state.epochs_completed;
  summary.first_val_mae = state.first_val_mae;
  summary.last_val_mae = state.last_val_mae;
  summary.stopped_early = state.stopped_early;
  summary.last_checkpoint = last_path.string();
  summary.steps = state.progress.step;
  summary.best_val_mae = state.progress.best_val_mae;
  return summary;
}

}  // namespace

Trainer::Trainer(Config cfg, std::string run_dir, bool resume, DistributedContext* distributed)
    : cfg_(std::move(cfg)), run_dir_(std::move(run_dir)), resume_(resume), distributed_(distributed) {}

TrainSummary Trainer::Run() {
  const TrainerOptions opt = ReadOptions<TrainerOptions>(cfg_);
  const fs::path run(run_dir_);
  const fs::path ckpt_dir = run / "checkpoints";
  const fs::path last_path = ckpt_dir / "last.pt";
  // A single process is a world of one: every collective below is then a no-op.
  std::unique_ptr<DistributedContext> single;
  if (distributed_ == nullptr) single = std::make_unique<DistributedContext>(DistributedOptions{});
  DistributedContext& dist = distributed_ != nullptr ? *distributed_ : *single;
  const bool is_main = dist.is_main();
  const bool resuming = PrepareRunFolder(cfg_, run, resume_, is_main);
  const std::string config_yaml = cfg_.ToYaml(false);
  TrainingData data = BuildData(cfg_, opt, dist);
  Optimisation o = BuildOptimisation(cfg_, opt, is_main);
  TrainLoopState state;
  TrainingProgress& progress = state.progress;
  JsonlLog log(run / "log.jsonl");
  if (resuming) Resume(last_path, o, log, is_main, progress);
  if (is_main) LogDataNotes(data, progress.step, log);
  // Same starting weights everywhere (the seed already gives them; this makes it a guarantee).
  dist.BroadcastParameters(*o.model);
  const bool sync_batchnorm = dist.world_size() > 1 && ReadOptions<DistributedOptions>(cfg_).sync_batchnorm;
  std::optional<ScopedBatchNormReducer> batchnorm_scope;
  if (sync_batchnorm) batchnorm_scope.emplace(dist.MakeBatchNormReducer());
  PlanSteps(opt, data, dist, state);
  state.resumed = resuming;

  const CheckpointSaver save = [&](const fs::path& path, TrainLoopState& s) {
    s.progress.elapsed_s = s.clock.ElapsedS();
    SaveCheckpoint(path.string(), *o.model, o.model->Name(), o.optimizer.get(), s.progress, config_yaml,
                   o.average ? &o.average->averaged() : nullptr);
  };
  std::function<EvaluationResult()> evaluate;
  if (data.val)
    evaluate = [&] { return EvaluateModel(o.Judged(), *data.val, *data.val_sampler, data.val_options); };
  Hooks hooks = BuildHooks(opt, dist, ckpt_dir, log, save, evaluate, o.average.has_value(), data.val_options.metric,
                           *o.model, sync_batchnorm, o.has_refinement);
  ClipTrainStep step{*data.loader, *o.model, *o.optimizer, *o.loss, *o.planes, o.clip_options, o.device, dist,
                     *o.schedule, o.average ? &*o.average : nullptr, opt.grad_clip_norm, opt.max_time_s,
                     hooks.loop.get()};

  state.clock = TrainClock{progress.elapsed_s, Clock::now()};  // a resumed run's earlier training time counts
  hooks.loop->Run(
      state,
      [&](int64_t epoch, int64_t batches_done) {
        data.loader->StartEpoch(epoch);
        for (int64_t skip = 0; skip < batches_done; ++skip) data.loader->Next();  // resume mid-epoch
      },
      step);

  spdlog::info("training done: {} steps, last checkpoint {}", progress.step, last_path.string());
  return Summarise(state, last_path);
}

}  // namespace rayfusion
