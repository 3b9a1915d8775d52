#include "data/prefetch_loader.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <numeric>

#include "core/config.h"
#include "core/error.h"
#include "core/option_binder.h"
#include "core/system_info.h"

namespace rayfusion {

void PrefetchLoaderOptions::Bind(OptionBinder& b) {
  b.Int("data.loader.num_workers", &num_workers, "background threads that read and prepare clips", 0, 64);
  b.Int("data.loader.prefetch", &prefetch_batches, "prepared batches kept ready ahead of the training step", 1, 1024);
  b.Int("train.batch_size", &batch_size, "clips per optimiser step, all ranks together (paper: 4)", 1, 4096);
  b.Int("system.seed", &seed);  // core/system_info.h
}

PrefetchLoader::PrefetchLoader(const ClipDataset& clips, PrefetchLoaderOptions options)
    : clips_(clips), options_(options) {
  RAYFUSION_CHECK(options_.num_workers >= 0, "data.loader.num_workers must be >= 0, got ", options_.num_workers);
  RAYFUSION_CHECK(options_.prefetch_batches >= 1, "data.loader.prefetch must be >= 1, got ", options_.prefetch_batches);
  RAYFUSION_CHECK(options_.batch_size >= 1, "train.batch_size must be >= 1, got ", options_.batch_size);
  RAYFUSION_CHECK(options_.world_size >= 1 && options_.rank >= 0 && options_.rank < options_.world_size,
                  "loader shard: rank ", options_.rank, " of world size ", options_.world_size, " is invalid");
  RAYFUSION_CHECK(clips_.NumClips() > 0, clips_.dataset().Name(), ": no training clip (", clips_.dataset().NumSequences(),
                  " sequences, clip length ", clips_.options().length, ")");
}

PrefetchLoader::~PrefetchLoader() { StopWorkers(); }

int64_t PrefetchLoader::PeakBatchesAhead() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return peak_ahead_;
}

void PrefetchLoader::PlanEpoch(int64_t epoch) {
  std::vector<int64_t> order(clips_.NumClips());
  std::iota(order.begin(), order.end(), 0);
  if (options_.shuffle) {
    SplitMix64 rng(MixSeed(MixSeed(options_.seed, 0x5A0FF1EULL), static_cast<uint64_t>(epoch)));
    for (size_t i = order.size(); i > 1; --i) std::swap(order[i - 1], order[rng.Below(i)]);
  }
  std::vector<std::vector<int64_t>> all;
  for (size_t i = 0; i < order.size(); i += options_.batch_size) {
    const size_t end = std::min(order.size(), i + static_cast<size_t>(options_.batch_size));
    if (options_.drop_last && end - i < static_cast<size_t>(options_.batch_size)) break;
    all.emplace_back(order.begin() + i, order.begin() + end);
  }
  // Every rank takes the same number of batches, or distributed steps would wait on each other forever.
  const int64_t per_rank = static_cast<int64_t>(all.size()) / options_.world_size;
  batches_.clear();
  for (int64_t i = 0; i < per_rank; ++i) batches_.push_back(all[i * options_.world_size + options_.rank]);
  const int64_t dropped = static_cast<int64_t>(all.size()) - per_rank * options_.world_size;
  if (dropped > 0 && epoch == 0)
    spdlog::info("loader: {} batches do not divide over {} ranks; the last {} are skipped each epoch", all.size(),
                 options_.world_size, dropped);
}

PrefetchLoader::Slot PrefetchLoader::Build(int64_t batch_index) const {
  Slot slot;
  int64_t current_clip = -1;
  try {
    std::vector<std::vector<Frame>> clips;
    for (int64_t clip : batches_[batch_index]) {
      current_clip = clip;
      const uint64_t seed = MixSeed(MixSeed(options_.seed, static_cast<uint64_t>(epoch_)), static_cast<uint64_t>(clip));
      clips.push_back(clips_.LoadClip(clip, seed));
    }
    current_clip = -1;
    slot.batch = MakeClipBatch(clips);
  } catch (const std::exception& e) {
    std::string where = "loader, batch " + std::to_string(batch_index);
    if (current_clip >= 0) {
      const ClipRef& ref = clips_.Clip(current_clip);
      where = StrCat(where, ", clip ", current_clip, " (sequence '", clips_.dataset().Sequence(ref.sequence).id,
                     "', frames ", ref.first_frame, "..", ref.first_frame + clips_.options().length - 1, ")");
    }
    slot.error = std::make_exception_ptr(Error(StrCat(where, ": ", e.what())));
  } catch (...) {
    slot.error = std::current_exception();
  }
  return slot;
}

void PrefetchLoader::WorkerLoop() {
  UseSerialComputeOnThisThread();  // or this thread's OpenMP team spins on the training step's cores
  std::unique_lock<std::mutex> lock(mutex_);
  while (true) {
    work_cv_.wait(lock, [&] {
      return stop_ || next_task_ >= NumBatches() || next_task_ < next_out_ + options_.prefetch_batches;
    });
    if (stop_ || next_task_ >= NumBatches()) return;
    const int64_t task = next_task_++;
    peak_ahead_ = std::max(peak_ahead_, next_task_ - next_out_);
    lock.unlock();
    Slot slot = Build(task);
    lock.lock();
    ready_[task] = std::move(slot);
    ready_cv_.notify_all();
  }
}

void PrefetchLoader::StopWorkers() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stop_ = true;
  }
  work_cv_.notify_all();
  for (std::thread& t : workers_) t.join();
  workers_.clear();
}

void PrefetchLoader::StartEpoch(int64_t epoch) {
  StopWorkers();
  epoch_ = epoch;
  PlanEpoch(epoch);
  {
    std::lock_guard<std::mutex> lock(mutex_);
    ready_.clear();
    next_task_ = 0;
    next_out_ = 0;
    stop_ = false;
  }
  for (int i = 0; i < options_.num_workers; ++i) workers_.emplace_back([this] { WorkerLoop(); });
}

std::optional<ClipBatch> PrefetchLoader::Next() {
  Slot slot;
  if (options_.num_workers == 0) {
    if (next_out_ >= NumBatches()) return std::nullopt;
    slot = Build(next_out_++);
    peak_ahead_ = std::max<int64_t>(peak_ahead_, 1);
  } else {
    std::unique_lock<std::mutex> lock(mutex_);
    if (next_out_ >= NumBatches()) return std::nullopt;
    ready_cv_.wait(lock, [&] { return ready_.count(next_out_) > 0; });
    auto it = ready_.find(next_out_);
    slot = std::move(it->second);
    ready_.erase(it);
    ++next_out_;
    work_cv_.notify_all();
  }
  if (slot.error) {
    StopWorkers();
    next_out_ = NumBatches();  // the epoch ends with the error
    std::rethrow_exception(slot.error);
  }
  return std::move(slot.batch);
}

}  // namespace rayfusion
