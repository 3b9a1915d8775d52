// Batch normalisation that can compute its batch statistics over every process of a data-parallel run
// (synchronous BatchNorm), so that N processes with batch b train exactly like one with batch N*b.
//
// The model layer knows nothing of process groups: the trainer installs a BatchNormReducer (a sum over
// processes) with ScopedBatchNormReducer. Without one, or in eval mode, the modules run the ordinary
// torch batch_norm, bit for bit. Parameter and buffer names are torch's (weight, bias, running_mean,
// running_var, num_batches_tracked), so checkpoints are unchanged.
//
// Synchronous forward: every process all-reduces per-channel (count, sum, sum of squares) and normalises
// with the global mean and biased variance; running_var is updated with the unbiased variance of the
// global batch. Backward all-reduces the per-channel sums of dy and dy * (x - mean), so the input gradient
// is that of the sum of every process's loss; weight and bias gradients stay local (the trainer's gradient
// all-reduce averages them like every other parameter).
#pragma once

#include <torch/torch.h>

#include <memory>

#include "core/non_copyable.h"
#include "models/kernels/batch_norm_activation.h"  // NormActivation

namespace rayfusion {

// Sums a tensor over every process, in place. Every process calls it the same number of times in the same
// order (the same model on the same shapes guarantees that).
class BatchNormReducer {
 public:
  virtual ~BatchNormReducer() = default;
  virtual void SumInPlace(torch::Tensor& t) = 0;
};

// Installs `reducer` process-wide for the object's lifetime (null = ordinary per-process statistics).
class ScopedBatchNormReducer : NonCopyable {
 public:
  explicit ScopedBatchNormReducer(std::shared_ptr<BatchNormReducer> reducer);
  ~ScopedBatchNormReducer();

 private:
  std::shared_ptr<BatchNormReducer> previous_;
};

// The reducer in force, or null.
std::shared_ptr<BatchNormReducer> ActiveBatchNormReducer();

// Synchronous batch norm of `x` (N x C x ...) with the global statistics; updates the running buffers
// when they are defined. `momentum` < 0 = cumulative average (1 / num_batches_tracked).
torch::Tensor SyncBatchNormForward(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias,
                                   torch::Tensor running_mean, torch::Tensor running_var,
                                   torch::Tensor num_batches_tracked, double momentum, double eps,
                                   BatchNormReducer& reducer);

// BatchNorm over N x C x (SpatialDims spatial axes) with torch's defaults (eps 1e-5, momentum 0.1,
// affine, running statistics) and torch's parameter and buffer names. Its own module rather than a
// subclass of torch::nn::BatchNorm{2,3}dImpl: libtorch does not export the base's virtual pretty_print,
// so a subclass does not link.
template <int SpatialDims>
class SyncBatchNormNdImpl : public torch::nn::Cloneable<SyncBatchNormNdImpl<SpatialDims>> {
 public:
  explicit SyncBatchNormNdImpl(int64_t num_features);
  void reset() override;
  // Ordinary batch norm (torch::batch_norm, as torch::nn::BatchNorm does) unless a reducer is installed
  // and the module is training.
  torch::Tensor forward(const torch::Tensor& x);
  void pretty_print(std::ostream& stream) const override;

  int64_t num_features;
  double eps = 1e-5;
  double momentum = 0.1;  // weight of the new batch in the running statistics
  torch::Tensor weight, bias, running_mean, running_var, num_batches_tracked;
};

using SyncBatchNorm2dImpl = SyncBatchNormNdImpl<2>;
TORCH_MODULE(SyncBatchNorm2d);
using SyncBatchNorm3dImpl = SyncBatchNormNdImpl<3>;
TORCH_MODULE(SyncBatchNorm3d);

// Torch's update of the running statistics from a training batch of `count` values per channel with mean
// `batch_mean` and biased variance `batch_var`: the running variance takes the unbiased one; momentum < 0 =
// cumulative average (1 / num_batches_tracked, counted here). Undefined buffers: nothing is kept. (For the
// batch norm + activation op, kernels/batch_norm_activation.h.)
void UpdateRunningStatistics(torch::Tensor& running_mean, torch::Tensor& running_var, torch::Tensor& num_batches_tracked,
                             double momentum, const torch::Tensor& batch_mean, const torch::Tensor& batch_var,
                             double count);

}  // namespace rayfusion
