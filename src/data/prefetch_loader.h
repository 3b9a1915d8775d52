// Background preparation of training batches: worker threads read clips (ClipDataset::LoadClip) and
// stack them (MakeClipBatch) into a bounded window of `prefetch_batches` batches ahead of the consumer,
// so memory stays bounded whatever the dataset's size. Batches come out in a fixed order (the epoch's
// seeded shuffle), whatever the number of threads, so runs are reproducible. For distributed training,
// rank r of world w takes every w-th batch, each rank getting the same number of batches.
#pragma once

#include <condition_variable>
#include <cstdint>
#include <exception>
#include <map>
#include <mutex>
#include <optional>
#include <thread>
#include <vector>

#include "core/non_copyable.h"
#include "data/batch.h"
#include "data/clip_dataset.h"

namespace rayfusion {

class Config;
class OptionBinder;

struct PrefetchLoaderOptions {
  int num_workers = 2;           // background threads; 0 = batches are prepared inside Next()
  int prefetch_batches = 4;      // batches prepared or in preparation ahead of the consumer, >= 1
  int64_t batch_size = 4;        // clips per batch
  bool shuffle = true;           // seeded per-epoch permutation of the clips
  bool drop_last = false;        // drop the last, smaller batch
  uint64_t seed = 0;             // shuffle, sparse sampling and augmentation all derive from it
  int rank = 0;                  // this process's shard ...
  int world_size = 1;            // ... of this many

  // data.loader.num_workers, data.loader.prefetch, train.batch_size, system.seed (rank 0 of 1;
  // core/option_binder.h).
  void Bind(OptionBinder& b);
};

class PrefetchLoader : NonCopyable {
 public:
  // `clips` must outlive the loader.
  PrefetchLoader(const ClipDataset& clips, PrefetchLoaderOptions options);
  ~PrefetchLoader();  // stops and joins the workers, also mid-epoch

  // Starts (or restarts) epoch `epoch`: new shuffle, workers begin preparing batches.
  void StartEpoch(int64_t epoch);
  // The next batch of this epoch, or nullopt at its end. Rethrows a worker's error (rayfusion::Error
  // naming the clip and, through the reader, the file); the epoch then ends.
  std::optional<ClipBatch> Next();

  // Batches this rank gets per epoch.
  int64_t NumBatches() const { return static_cast<int64_t>(batches_.size()); }
  // The clip indices of batch `i` of the current epoch (for logs and tests).
  const std::vector<int64_t>& BatchClips(int64_t i) const { return batches_.at(i); }
  // Most batches that were prepared-or-in-preparation but not yet consumed at any time (<= prefetch).
  int64_t PeakBatchesAhead() const;

 private:
  struct Slot {
    std::optional<ClipBatch> batch;
    std::exception_ptr error;
  };
  void PlanEpoch(int64_t epoch);
  Slot Build(int64_t batch_index) const;
  void WorkerLoop();
  void StopWorkers();

  const ClipDataset& clips_;
  PrefetchLoaderOptions options_;
  int64_t epoch_ = 0;
  std::vector<std::vector<int64_t>> batches_;

  mutable std::mutex mutex_;
  std::condition_variable work_cv_;   // workers wait for room in the window
  std::condition_variable ready_cv_;  // the consumer waits for its batch
  std::map<int64_t, Slot> ready_;
  int64_t next_task_ = 0;      // next batch a worker starts
  int64_t next_out_ = 0;       // next batch Next() returns
  int64_t peak_ahead_ = 0;
  bool stop_ = false;
  std::vector<std::thread> workers_;
};

}  // namespace rayfusion
