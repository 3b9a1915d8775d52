#include "train/trainer.h"

#include <ATen/CPUGeneratorImpl.h>
#include <spdlog/spdlog.h>
#include <torch/torch.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <mutex>
#include <optional>

#include "core/error.h"
#include "core/file_util.h"
#include "core/system_info.h"
#include "data/batch.h"
#include "data/clip_dataset.h"
#include "data/prefetch_loader.h"
#include "data/sequence_dataset.h"
#include "data/sparse_sampler.h"
#include "eval/metrics_record.h"
#include "eval/sequence_evaluator.h"
#include "models/batch_norm.h"
#include "models/model_registry.h"
#include "train/checkpoint.h"
#include "train/distributed.h"
#include "train/losses.h"
#include "train/lr_schedule.h"
#include "train/step_diagnostics.h"
#include "train/weight_average.h"

namespace rayfusion {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
using nlohmann::json;

TrainerOptions TrainerOptions::FromConfig(const Config& cfg) {
  TrainerOptions o;
  o.epochs = cfg.GetInt("train.epochs");
  o.max_steps = cfg.GetInt("train.max_steps");
  o.max_time_s = cfg.GetDouble("train.max_time_s");
  o.lr = cfg.GetDouble("train.lr");
  o.weight_decay = cfg.GetDouble("train.weight_decay");
  o.schedule = LrScheduleOptions::FromConfig(cfg);
  o.grad_clip_norm = cfg.GetDouble("train.grad_clip_norm");
  o.ema_decay = cfg.GetDouble("train.ema_decay");
  o.clip_step = ClipStepOptions::FromConfig(cfg);
  o.log_every_steps = cfg.GetInt("train.log_every_steps");
  o.val_every_steps = cfg.GetInt("train.val_every_steps");
  o.val_max_frames = cfg.GetInt("train.val_max_frames");
  o.checkpoint_every_steps = cfg.GetInt("train.checkpoint_every_steps");
  return o;
}

void CheckFiniteLoss(double loss, int64_t step, int64_t epoch, const std::string& last_checkpoint) {
  if (std::isfinite(loss)) return;
  Fail("loss is not finite (", loss, ") at step ", step, " (epoch ", epoch, "); stopping. The last good checkpoint is ",
       fs::exists(last_checkpoint) ? last_checkpoint : std::string("none (no checkpoint written yet)"),
       "; resume from it with a lower train.lr or with train.grad_clip_norm set.");
}

Config LoadRunConfig(const std::string& run_dir, const std::vector<std::string>& overrides) {
  const fs::path path = fs::path(run_dir) / "config.yaml";
  RAYFUSION_CHECK(fs::exists(path), "cannot resume ", run_dir, ": ", path.string(), " does not exist (not a run folder?)");
  return Config::Load(path.string(), overrides);
}

namespace {

// Appends one JSON line and flushes, so a crash loses at most the line being written.
class JsonlLog {
 public:
  explicit JsonlLog(fs::path path) : path_(std::move(path)) {}
  // Keeps only records whose step is <= `step` (a resumed run replays the steps after its checkpoint).
  void TruncateAfter(int64_t step) {
    if (!fs::exists(path_)) return;
    std::string kept;
    for (const auto& line : ReadLines(path_)) {
      try {
        if (json::parse(line).value("step", int64_t{0}) <= step) kept += line + "\n";
      } catch (const json::exception&) {
        // A line cut by a crash: drop it.
      }
    }
    AtomicWriteFile(path_, kept);
  }
  void Write(const json& record) {
    std::ofstream out(path_, std::ios::app);
    RAYFUSION_CHECK(out.good(), "cannot append to ", path_.string());
    out << record.dump() << "\n";
    out.flush();
  }

 private:
  fs::path path_;
};

std::string FormatDuration(double seconds) {
  if (seconds < 0 || !std::isfinite(seconds)) return "?";
  const int64_t s = static_cast<int64_t>(seconds);
  return s >= 3600 ? StrCat(s / 3600, "h", (s % 3600) / 60, "m") : StrCat(s / 60, "m", s % 60, "s");
}

}  // namespace

Trainer::Trainer(Config cfg, std::string run_dir, bool resume, DistributedContext* distributed)
    : cfg_(std::move(cfg)), run_dir_(std::move(run_dir)), resume_(resume), distributed_(distributed) {}

TrainSummary Trainer::Run() {
  const TrainerOptions opt = TrainerOptions::FromConfig(cfg_);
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
  RAYFUSION_CHECK(train_data->NumSequences() > 0 && train_data->TotalFrames() > 0, "data.root '",
                  cfg_.GetString("data.root"), "' has no training frames for data.name '", cfg_.GetString("data.name"),
                  "' (split '", cfg_.GetString("data.train_split"), "')");
  for (const auto& note : train_data->Notes()) spdlog::info("train data: {}", note);
  ClipDataset clips(*train_data, SparseSampler(SparseSamplerOptions::FromConfig(cfg_, false)), ClipOptions::FromConfig(cfg_));
  RAYFUSION_CHECK(clips.NumClips() > 0, "no training clip of data.clip.length = ", cfg_.GetInt("data.clip.length"),
                  " frames fits in the training sequences (the longest has fewer frames)");
  PrefetchLoaderOptions loader_options = PrefetchLoaderOptions::FromConfig(cfg_);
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
  EvaluationOptions val_options = EvaluationOptions::FromConfig(cfg_);
  val_options.max_frames_total = opt.val_max_frames;

  // Model, optimiser, loss.
  const torch::Device device(cfg_.GetString("system.device") == "cuda" ? torch::kCUDA : torch::kCPU);
  // Seed right before building so that initial weights depend on system.seed alone.
  torch::manual_seed(static_cast<uint64_t>(cfg_.GetInt("system.seed")));
  DepthVideoModel model = BuildModel(cfg_);
  model->to(device);
  const auto counts = model->ParameterCounts();
  const bool has_refinement = counts.count("refinement") && counts.at("refinement") > 0;
  torch::optim::AdamW optimizer(model->parameters(), torch::optim::AdamWOptions(opt.lr).weight_decay(opt.weight_decay));
  const LrSchedule schedule(opt.schedule);
  const DepthPlanes planes = DepthPlanes::FromConfig(cfg_);
  RayFusionLoss loss(planes, LossWeights::FromConfig(cfg_));
  ClipStepOptions clip_options = opt.clip_step;
  clip_options.has_refinement = has_refinement;

  // The weight average lives on rank 0, which validates and writes the checkpoints. Its model is built with
  // the RNG state put back, so that the data order and sampling do not depend on whether it is kept.
  std::optional<WeightAverage> average;
  std::shared_ptr<DepthVideoModelImpl> averaged_model;
  if (opt.ema_decay > 0 && is_main) {
    auto generator = at::detail::getDefaultCPUGenerator();
    torch::Tensor rng;
    {
      std::lock_guard<std::mutex> lock(generator.mutex());
      rng = generator.get_state();
    }
    averaged_model = BuildModel(cfg_);  // draws initial weights from the generator (then overwritten)
    {
      std::lock_guard<std::mutex> lock(generator.mutex());
      generator.set_state(rng);
    }
    averaged_model->to(device);
    average.emplace(averaged_model, *model, opt.ema_decay);
  }
  // What validation, best.pt and the summary judge: the averaged weights where they are kept.
  DepthVideoModelImpl& judged = averaged_model ? *averaged_model : *model;

  TrainingProgress progress;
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
  if (is_main)
    log.Write({{"type", "data_notes"}, {"step", progress.step}, {"train", train_data->Notes()},
               {"val", val_data ? val_data->Notes() : std::vector<std::string>{}}});
  // Same starting weights everywhere (the seed already gives them; this makes it a guarantee).
  dist.BroadcastParameters(*model);
  const bool sync_batchnorm = dist.world_size() > 1 && cfg_.GetBool("train.distributed.sync_batchnorm");
  std::optional<ScopedBatchNormReducer> batchnorm_scope;
  if (sync_batchnorm) batchnorm_scope.emplace(dist.MakeBatchNormReducer());

  TrainSummary summary;
  summary.best_val_mae = progress.best_val_mae;
  // Batches per epoch of this rank (the loader plans an epoch only when it starts): whole rank-sized
  // batches (or all of them), dealt round-robin, the remainder that does not divide over the ranks skipped.
  const int64_t per_rank = loader_options.batch_size;
  const int64_t batches_per_epoch = (loader_options.drop_last ? clips.NumClips() / per_rank
                                                              : (clips.NumClips() + per_rank - 1) / per_rank) /
                                    dist.world_size();
  const int64_t planned_steps = opt.max_steps > 0 ? std::min(opt.max_steps, opt.epochs * batches_per_epoch)
                                                  : opt.epochs * batches_per_epoch;
  std::vector<fs::path> snapshots;

  const auto start = Clock::now();
  const double elapsed_before_s = progress.elapsed_s;  // a resumed run's earlier training time
  auto elapsed_s = [&] { return elapsed_before_s + std::chrono::duration<double>(Clock::now() - start).count(); };
  auto save = [&](const fs::path& path) {
    progress.elapsed_s = elapsed_s();
    SaveCheckpoint(path.string(), *model, model->Name(), &optimizer, progress, config_yaml,
                   average ? &average->averaged() : nullptr);
  };
  auto save_periodic = [&] {
    save(last_path);
    const fs::path snap = ckpt_dir / StrCat("step_", progress.step, ".pt");
    AtomicCopyFile(last_path, snap);  // never a partial snapshot under its final name
    snapshots.push_back(snap);
    while (snapshots.size() > 2) {
      fs::remove(snapshots.front());
      snapshots.erase(snapshots.begin());
    }
    summary.last_checkpoint = last_path.string();
  };
  auto validate = [&] {
    if (!val_data) return;
    const auto start = Clock::now();
    const EvaluationResult r = EvaluateModel(judged, *val_data, val_sampler, val_options);
    json record = MetricsRecordToJson(MakeMetricsRecord(r, val_options.metric), MetricsLayout::kValidation);
    record["type"] = "val";
    record["weights"] = average ? "averaged" : "trained";
    record["step"] = progress.step;
    record["epoch"] = progress.epoch;
    record["seconds"] = std::chrono::duration<double>(Clock::now() - start).count();
    log.Write(record);
    spdlog::info("val step {}: MAE {:.4f} RMSE {:.4f} {} over {} frames", progress.step, r.mean.mae, r.mean.rmse,
                 val_options.metric.DistanceUnit(), r.frames);
    if (summary.first_val_mae < 0) summary.first_val_mae = r.mean.mae;
    summary.last_val_mae = r.mean.mae;
    if (r.frames > 0 && (progress.best_val_mae < 0 || r.mean.mae < progress.best_val_mae)) {
      progress.best_val_mae = r.mean.mae;
      summary.best_val_mae = r.mean.mae;
      save(best_path);
    }
  };

  if (!resume_ && opt.val_every_steps > 0) dist.MainOnly(validate, "validation");  // the starting point of the curve

  const int64_t start_step = progress.step;
  bool stop = false;
  // Time the step spent waiting for the loader's next batch, summed since the last logged step: the
  // loader should never make the step wait (its threads prepare clips while the step runs).
  double loader_wait_s = 0.0;
  int64_t steps_since_log = 0;
  for (int64_t epoch = progress.epoch; epoch < opt.epochs && !stop; ++epoch) {
    progress.epoch = epoch;
    loader.StartEpoch(epoch);
    for (int64_t skip = 0; skip < progress.batch_in_epoch; ++skip) loader.Next();  // resume mid-epoch
    auto wait_start = Clock::now();
    while (auto batch = loader.Next()) {
      loader_wait_s += std::chrono::duration<double>(Clock::now() - wait_start).count();
      ++steps_since_log;
      model->train();
      optimizer.zero_grad();
      // Decided before the step (the diagnostics are gathered while it runs) for the step number it will end on.
      const bool log_this_step = is_main && ((progress.step + 1) % opt.log_every_steps == 0 || progress.step + 1 == planned_steps);
      std::vector<StepInput> frames;
      std::vector<torch::Tensor> gts;
      for (const FrameBatch& frame_batch : *batch) {
        const FrameBatch on_device = ToDevice(frame_batch, device);
        RAYFUSION_CHECK(on_device.gt_depth_m.defined(), "training frame ", frame_batch.frame_ids.at(0),
                        " of sequence ", frame_batch.sequence_ids.at(0), " has no ground truth");
        frames.push_back(ToStepInput(on_device));
        gts.push_back(on_device.gt_depth_m);
      }
      const ClipStepResult clip_step = ForwardBackwardClip(*model, *loss, planes, frames, gts, clip_options, log_this_step);
      std::map<std::string, double> terms = clip_step.terms;
      json per_frame = json::array();  // diagnostics of each frame of the clip, on logged steps
      for (size_t t = 0; t < clip_step.diagnostics.size(); ++t) {
        const FrameDiagnostics& d = clip_step.diagnostics[t];
        json frame = {{"fused", static_cast<bool>(clip_step.fused[t])}, {"plane_entropy", d.plane_entropy},
                      {"coarse_mae_m", d.coarse_mae_m}, {"refined_mae_m", d.refined_mae_m},
                      {"floor_share", d.floor_share}, {"far_from_coarse_share", d.far_from_coarse_share}};
        for (const auto& [k, v] : clip_step.frame_terms[t]) frame[k] = v;
        per_frame.push_back(frame);
      }
      const std::map<std::string, double> grad_norms =
          log_this_step ? GradientNormsPerStage(*model) : std::map<std::string, double>{};
      const double elapsed = elapsed_s();
      // The loss terms and this rank's time-limit flag travel with the gradients: every rank logs the
      // global-batch loss, and all stop on the same step (one rank's clock running out stops all).
      std::vector<double> scalars;
      for (const auto& [k, v] : terms) scalars.push_back(v);
      scalars.push_back(opt.max_time_s > 0 && elapsed >= opt.max_time_s ? 1.0 : 0.0);
      scalars = dist.AllReduceGradients(*model, scalars);
      size_t next_scalar = 0;
      for (auto& [k, v] : terms) v = scalars[next_scalar++];
      const bool out_of_time = scalars.back() > 0;
      CheckFiniteLoss(terms["total"], progress.step + 1, epoch, last_path.string());
      if (opt.grad_clip_norm > 0) torch::nn::utils::clip_grad_norm_(model->parameters(), opt.grad_clip_norm);
      // The share of the budget done decides a cosine rate; every rank computes it from the same step (the
      // time share may differ by a rank's clock: harmless, the rates then differ by far less than a step's).
      const double fraction_done =
          std::max(static_cast<double>(progress.step) / std::max<int64_t>(planned_steps, 1),
                   opt.max_time_s > 0 ? elapsed / opt.max_time_s : 0.0);
      progress.lr = schedule.Apply(optimizer, {epoch, progress.step, fraction_done});
      optimizer.step();
      ++progress.step;
      if (average) average->Update(*model, progress.step);
      ++progress.batch_in_epoch;

      const int64_t done_here = progress.step - start_step;
      if (log_this_step) {
        const int64_t frames = done_here * global_batch * static_cast<int64_t>(batch->size());
        const double steps_per_s = done_here / std::max(elapsed, 1e-9);
        double eta = (planned_steps - progress.step) / std::max(steps_per_s, 1e-9);
        if (opt.max_time_s > 0) eta = std::min(eta, opt.max_time_s - elapsed);
        const double wait_ms = 1000.0 * loader_wait_s / std::max<int64_t>(steps_since_log, 1);
        spdlog::info("step {}/{} epoch {} loss {:.4f} (l1 {:.4f} ce {:.4f}{}) lr {:.2e} {:.2f} frames/s (loader wait "
                     "{:.0f} ms/step) ETA {} rss {:.0f} MiB",
                     progress.step, planned_steps, epoch, terms["total"], terms["l1"], terms["ce"],
                     has_refinement ? fmt::format(" spn_l1 {:.4f}", terms["spn_l1"]) : "", progress.lr,
                     frames / std::max(elapsed, 1e-9), wait_ms, FormatDuration(eta), ResidentMemoryMiB());
        json record = {{"type", "train"}, {"step", progress.step}, {"epoch", epoch}, {"lr", progress.lr},
                       {"frames_per_s", frames / std::max(elapsed, 1e-9)}, {"eta_s", eta}, {"elapsed_s", elapsed},
                       {"loader_wait_ms_per_step", wait_ms}};
        loader_wait_s = 0.0;
        steps_since_log = 0;
        for (const auto& [k, v] : terms) record[k == "total" ? "loss" : k] = v;
        record["frames"] = per_frame;
        record["grad_norm"] = grad_norms;
        log.Write(record);
      }
      const bool out_of_steps = opt.max_steps > 0 && progress.step >= opt.max_steps;
      // Validate first so that the checkpoint records the best MAE including this step.
      if (opt.val_every_steps > 0 && progress.step % opt.val_every_steps == 0) dist.MainOnly(validate, "validation");
      // The others go on to the next step and wait for rank 0 in its gradient all-reduce.
      if (is_main && progress.step % opt.checkpoint_every_steps == 0) save_periodic();
      if (out_of_steps || out_of_time) {
        stop = true;
        summary.stopped_early = epoch + 1 < opt.epochs || progress.batch_in_epoch < batches_per_epoch;
        break;
      }
      wait_start = Clock::now();
    }
    if (!stop) {
      ++summary.epochs_completed;
      progress.batch_in_epoch = 0;
      if (epoch + 1 < opt.epochs) progress.epoch = epoch + 1;
    }
  }
  if (!stop) progress.epoch = opt.epochs;
  if (dist.world_size() > 1) {
    // Identical updates keep the ranks' weights bit-identical; a difference means a rank diverged.
    // Unsynchronised BatchNorm statistics legitimately differ (rank 0's are the ones saved).
    const double difference = dist.MaxDifferenceFromMain(*model, /*include_buffers=*/sync_batchnorm);
    if (difference != 0.0)
      spdlog::warn("distributed: the ranks' weights differ from rank 0's by up to {} after step {}", difference,
                   progress.step);
    if (is_main)
      log.Write({{"type", "distributed"}, {"step", progress.step}, {"world_size", dist.world_size()},
                 {"sync_batchnorm", sync_batchnorm}, {"max_weight_difference", difference}});
  }
  dist.MainOnly(
      [&] {
        if (opt.val_every_steps == 0 || progress.step % opt.val_every_steps != 0) validate();
        save_periodic();
      },
      "final validation and checkpoint");
  summary.last_checkpoint = last_path.string();
  summary.steps = progress.step;
  summary.best_val_mae = progress.best_val_mae;
  spdlog::info("training done: {} steps, last checkpoint {}", progress.step, last_path.string());
  return summary;
}

}  // namespace rayfusion
