// Distributed data-parallel training on PyTorch's own c10d engine (ProcessGroupGloo over a TCPStore),
// the engine torchrun / DDP use, so one binary runs on one machine (`rayfusion train --nproc N`) or on
// several hosts (the usual MASTER_ADDR / MASTER_PORT / RANK / WORLD_SIZE variables).
//
// Every collective runs under train.distributed.timeout_s: a rank that dies or hangs makes the others fail
// with a rayfusion::Error naming the operation, instead of waiting forever. Work that rank 0 does alone
// (validation, checkpoints) is waited for through the store (MainOnly), up to train.distributed.main_wait_s;
// rank 0 dying ends that wait at once, because its store connection closes.
#pragma once

#include <torch/torch.h>

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "core/non_copyable.h"
#include "models/batch_norm.h"
#include "train/train_options.h"

namespace rayfusion {

// True when this binary was built with Gloo (RAYFUSION_WITH_DISTRIBUTED).
bool DistributedAvailable();

class DistributedContext : NonCopyable {
 public:
  // Joins the process group (rank 0 serves the TCPStore); waits for every rank up to timeout_s. Fails
  // clearly when built without Gloo. A world of 1 opens no socket and every call below is local.
  explicit DistributedContext(const DistributedOptions& options);
  ~DistributedContext();

  int rank() const { return options_.rank; }
  int world_size() const { return options_.world_size; }
  bool is_main() const { return options_.rank == 0; }
  const DistributedOptions& options() const { return options_; }

  // Sums `t` (a contiguous CPU tensor) over all ranks, in place.
  void AllReduceSum(torch::Tensor& t, const char* what);
  // Copies rank 0's `t` into every rank's `t`.
  void Broadcast(torch::Tensor& t, const char* what);

  // Rank 0's parameters and buffers into every rank (start, and after a resume).
  void BroadcastParameters(torch::nn::Module& model);
  // Averages every defined gradient over the ranks through one flat buffer, and `scalars` (losses for the
  // log, stop flags) with them: one collective per step. Returns the averaged scalars. Every rank has the
  // same set of defined gradients (same model, same code path).
  std::vector<double> AllReduceGradients(torch::nn::Module& model, const std::vector<double>& scalars);
  // The sum over ranks of max |w_rank - w_rank0| over the parameters (and buffers): an upper bound of the
  // largest difference, 0 exactly when every rank holds rank 0's weights.
  double MaxDifferenceFromMain(torch::nn::Module& model, bool include_buffers);
  // Rank 0 runs `fn` while the other ranks wait for it (up to main_wait_s). `fn` must not call collectives.
  void MainOnly(const std::function<void()>& fn, const char* what);

  // A BatchNormReducer summing over this group (for ScopedBatchNormReducer).
  std::shared_ptr<BatchNormReducer> MakeBatchNormReducer();

 private:
  struct Impl;
  DistributedOptions options_;
  std::unique_ptr<Impl> impl_;
  int64_t main_only_calls_ = 0;
};

}  // namespace rayfusion
