#include "models/batch_norm.h"

#include <mutex>

#include "core/error.h"

namespace rayfusion {

namespace {

std::mutex g_reducer_mutex;
std::shared_ptr<BatchNormReducer> g_reducer;

// Every dimension but the channels (1).
std::vector<int64_t> ReduceDims(const torch::Tensor& x) {
  std::vector<int64_t> dims{0};
  for (int64_t d = 2; d < x.dim(); ++d) dims.push_back(d);
  return dims;
}

// C -> 1 x C x 1 x ... for broadcasting against x.
torch::Tensor PerChannel(const torch::Tensor& v, const torch::Tensor& x) {
  std::vector<int64_t> shape(x.dim(), 1);
  shape[1] = x.size(1);
  return v.view(shape);
}

// y = (x - mean) * invstd * weight + bias with `mean` and `invstd` the global batch statistics
// (computed by the caller); backward differentiates through them with two global sums.
class SyncBatchNormFunction : public torch::autograd::Function<SyncBatchNormFunction> {
 public:
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, torch::Tensor x, torch::Tensor weight,
                               torch::Tensor bias, torch::Tensor mean, torch::Tensor invstd, double count,
                               BatchNormReducer* reducer) {
    torch::Tensor scale = invstd;
    if (weight.defined()) scale = scale * weight;
    torch::Tensor shift = -mean * scale;
    if (bias.defined()) shift = shift + bias;
    ctx->save_for_backward({x, weight, mean, invstd});
    ctx->saved_data["count"] = count;
    ctx->saved_data["has_bias"] = bias.defined();
    ctx->saved_data["reducer"] = reinterpret_cast<int64_t>(reducer);
    return x * PerChannel(scale, x) + PerChannel(shift, x);
  }

  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grad_outputs) {
    const auto saved = ctx->get_saved_variables();
    const torch::Tensor& x = saved[0];
    const torch::Tensor& weight = saved[1];
    const torch::Tensor& mean = saved[2];
    const torch::Tensor& invstd = saved[3];
    const double count = ctx->saved_data["count"].toDouble();
    // The reducer of the forward pass must still be installed: the sums below are collectives every
    // process runs in the same order.
    const auto reducer = ActiveBatchNormReducer();
    RAYFUSION_CHECK(reducer && reinterpret_cast<int64_t>(reducer.get()) == ctx->saved_data["reducer"].toInt(),
                    "synchronous BatchNorm: backward ran outside the ScopedBatchNormReducer of its forward pass");
    const torch::Tensor gy = grad_outputs[0].contiguous();
    const auto dims = ReduceDims(x);
    const int64_t channels = x.size(1);

    const torch::Tensor xmu = x - PerChannel(mean, x);
    const torch::Tensor sum_dy = gy.sum(dims);
    const torch::Tensor sum_dy_xmu = (gy * xmu).sum(dims);
    // The input gradient needs the sums over the global batch; weight and bias keep the local ones.
    torch::Tensor global = torch::cat({sum_dy, sum_dy_xmu});
    reducer->SumInPlace(global);
    const torch::Tensor mean_dy = global.slice(0, 0, channels) / count;
    const torch::Tensor mean_dy_xmu = global.slice(0, channels, 2 * channels) / count;

    torch::Tensor scale = invstd;
    if (weight.defined()) scale = scale * weight;
    const torch::Tensor gx = (gy - PerChannel(mean_dy, x) - xmu * PerChannel(invstd * invstd * mean_dy_xmu, x)) *
                             PerChannel(scale, x);
    torch::Tensor gw, gb;
    if (weight.defined()) gw = sum_dy_xmu * invstd;
    if (ctx->saved_data["has_bias"].toBool()) gb = sum_dy;
    return {gx, gw, gb, torch::Tensor(), torch::Tensor(), torch::Tensor(), torch::Tensor()};
  }
};

}  // namespace

ScopedBatchNormReducer::ScopedBatchNormReducer(std::shared_ptr<BatchNormReducer> reducer) {
  std::lock_guard<std::mutex> lock(g_reducer_mutex);
  previous_ = std::move(g_reducer);
  g_reducer = std::move(reducer);
}

ScopedBatchNormReducer::~ScopedBatchNormReducer() {
  std::lock_guard<std::mutex> lock(g_reducer_mutex);
  g_reducer = std::move(previous_);
}

std::shared_ptr<BatchNormReducer> ActiveBatchNormReducer() {
  std::lock_guard<std::mutex> lock(g_reducer_mutex);
  return g_reducer;
}

torch::Tensor SyncBatchNormForward(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias,
                                   torch::Tensor running_mean, torch::Tensor running_var,
                                   torch::Tensor num_batches_tracked, double momentum, double eps,
                                   BatchNormReducer& reducer) {
  RAYFUSION_CHECK(x.dim() >= 2, "synchronous BatchNorm: input of ", x.dim(), " dimensions, need N x C x ...");
  const int64_t channels = x.size(1);
  torch::Tensor mean, invstd;
  double count = 0;
  {
    torch::NoGradGuard no_grad;
    const auto dims = ReduceDims(x);
    const double local_count = static_cast<double>(x.numel() / std::max<int64_t>(channels, 1));
    // Local mean and centred variance in float (accurate), combined in double so that
    // E[x^2] - E[x]^2 over the global batch does not cancel.
    const auto [local_var, local_mean] = torch::var_mean(x, dims, /*unbiased=*/false);
    const torch::Tensor mean_d = local_mean.to(torch::kDouble);
    torch::Tensor stats = torch::cat({torch::full({1}, local_count, mean_d.options()), mean_d * local_count,
                                      (local_var.to(torch::kDouble) + mean_d * mean_d) * local_count});
    reducer.SumInPlace(stats);
    count = stats[0].item<double>();
    RAYFUSION_CHECK(count > 1, "synchronous BatchNorm: the global batch has ", count,
                    " values per channel; need more than 1 in training mode");
    const torch::Tensor mean_global = stats.slice(0, 1, 1 + channels) / count;
    const torch::Tensor var = (stats.slice(0, 1 + channels, 1 + 2 * channels) / count - mean_global * mean_global)
                                  .clamp_min(0.0);
    mean = mean_global.to(x.scalar_type());
    invstd = (var + eps).rsqrt().to(x.scalar_type());

    UpdateRunningStatistics(running_mean, running_var, num_batches_tracked, momentum, mean_global, var, count);
  }
  return SyncBatchNormFunction::apply(x, weight, bias, mean, invstd, count, &reducer);
}

template <int SpatialDims>
SyncBatchNormNdImpl<SpatialDims>::SyncBatchNormNdImpl(int64_t features) : num_features(features) {
  reset();
}

template <int SpatialDims>
void SyncBatchNormNdImpl<SpatialDims>::reset() {
  weight = this->register_parameter("weight", torch::ones({num_features}));
  bias = this->register_parameter("bias", torch::zeros({num_features}));
  running_mean = this->register_buffer("running_mean", torch::zeros({num_features}));
  running_var = this->register_buffer("running_var", torch::ones({num_features}));
  num_batches_tracked = this->register_buffer("num_batches_tracked", torch::tensor(0, torch::kLong));
}

template <int SpatialDims>
torch::Tensor SyncBatchNormNdImpl<SpatialDims>::forward(const torch::Tensor& x) {
  RAYFUSION_CHECK(x.dim() == SpatialDims + 2, "BatchNorm", SpatialDims, "d: expected a ", SpatialDims + 2,
                  "-D input (N x C x ...), got ", x.sizes());
  const auto reducer = ActiveBatchNormReducer();
  if (reducer && this->is_training())
    return SyncBatchNormForward(x, weight, bias, running_mean, running_var, num_batches_tracked, momentum, eps,
                                *reducer);
  // What torch::nn::BatchNorm's forward does.
  double factor = 0.0;
  if (this->is_training()) {
    num_batches_tracked += 1;
    factor = momentum;
  }
  return torch::batch_norm(x, weight, bias, running_mean, running_var, this->is_training(), factor, eps,
                           at::globalContext().userEnabledCuDNN());
}

template <int SpatialDims>
void SyncBatchNormNdImpl<SpatialDims>::pretty_print(std::ostream& stream) const {
  stream << "rayfusion::SyncBatchNorm" << SpatialDims << "d(" << num_features << ", eps=" << eps
         << ", momentum=" << momentum << ")";
}

void UpdateRunningStatistics(torch::Tensor& running_mean, torch::Tensor& running_var, torch::Tensor& num_batches_tracked,
                             double momentum, const torch::Tensor& batch_mean, const torch::Tensor& batch_var,
                             double count) {
  if (!running_mean.defined() || !running_var.defined()) return;
  torch::NoGradGuard no_grad;
  double factor = momentum;
  if (num_batches_tracked.defined()) {
    num_batches_tracked += 1;
    if (momentum < 0) factor = 1.0 / num_batches_tracked.item<double>();
  }
  if (factor < 0) factor = 0.0;  // no momentum and no counter: torch leaves the stats unchanged too
  running_mean.mul_(1 - factor).add_(batch_mean.to(running_mean.scalar_type()), factor);
  running_var.mul_(1 - factor).add_((batch_var * (count / (count - 1))).to(running_var.scalar_type()), factor);
}

template class SyncBatchNormNdImpl<2>;
template class SyncBatchNormNdImpl<3>;

}  // namespace rayfusion
