#include "models/batch_norm.h"

#include <gtest/gtest.h>

#include <condition_variable>
#include <mutex>
#include <thread>

namespace rayfusion {
namespace {

// A real all-reduce between the threads of one process: each of `parties` callers contributes its tensor,
// all of them get the sum. Lets a test run N "processes" of synchronous BN side by side.
class ThreadAllReduce : public BatchNormReducer {
 public:
  explicit ThreadAllReduce(int parties) : parties_(parties) {}
  void SumInPlace(torch::Tensor& t) override {
    std::unique_lock<std::mutex> lock(mutex_);
    const int64_t round = round_;
    sum_ = arrived_ == 0 ? t.clone() : sum_ + t;
    if (++arrived_ == parties_) {
      result_ = sum_;
      arrived_ = 0;
      ++round_;
      cv_.notify_all();
    } else {
      cv_.wait(lock, [&] { return round_ != round; });
    }
    t.copy_(result_);
  }

 private:
  const int parties_;
  std::mutex mutex_;
  std::condition_variable cv_;
  int arrived_ = 0;
  int64_t round_ = 0;
  torch::Tensor sum_, result_;
};

TEST(SyncBatchNorm, WithoutAReducerIsTheOrdinaryBatchNormBitForBit) {
  torch::manual_seed(3);
  torch::nn::BatchNorm2d reference(5);
  SyncBatchNorm2d sync(5);
  // Same parameter and buffer names: checkpoints of either load into the other.
  const auto ref_params = reference->named_parameters(), sync_params = sync->named_parameters();
  ASSERT_EQ(ref_params.keys(), sync_params.keys());
  ASSERT_EQ(reference->named_buffers().keys(), sync->named_buffers().keys());
  {
    torch::NoGradGuard no_grad;
    for (const auto& p : ref_params) p.value().uniform_(0.5, 1.5);
    for (const auto& p : sync_params) p.value().copy_(ref_params[p.key()]);
  }
  const torch::Tensor x = torch::randn({3, 5, 4, 6}) * 2 + 1;
  EXPECT_TRUE(torch::equal(reference->forward(x), sync->forward(x)));
  EXPECT_TRUE(torch::equal(reference->running_var, sync->running_var));
  reference->eval();
  sync->eval();
  EXPECT_TRUE(torch::equal(reference->forward(x), sync->forward(x)));
}

// Two "processes" with half the batch each match one process with the whole batch: outputs, running
// statistics, the input gradient and the summed weight / bias gradients.
TEST(SyncBatchNorm, TwoShardsMatchTheCombinedBatch) {
  torch::manual_seed(5);
  const torch::Tensor x = torch::randn({4, 3, 2, 5, 6}) * 3 + 2;  // N x C x D x H x W
  const torch::Tensor probe = torch::randn_like(x);                // makes the loss depend on every output

  SyncBatchNorm3d whole(3);
  {
    torch::NoGradGuard no_grad;
    whole->weight.uniform_(0.5, 1.5);
    whole->bias.uniform_(-0.5, 0.5);
  }
  const torch::Tensor xw = x.clone().requires_grad_(true);
  const torch::Tensor yw = whole->forward(xw);
  (yw * probe).sum().backward();

  auto reducer = std::make_shared<ThreadAllReduce>(2);
  ScopedBatchNormReducer scope(reducer);
  std::vector<SyncBatchNorm3d> shards{SyncBatchNorm3d(3), SyncBatchNorm3d(3)};
  std::vector<torch::Tensor> xs(2), ys(2);
  std::vector<std::thread> threads;
  for (int r = 0; r < 2; ++r) {
    {
      torch::NoGradGuard no_grad;
      shards[r]->weight.copy_(whole->weight);
      shards[r]->bias.copy_(whole->bias);
    }
    threads.emplace_back([&, r] {
      xs[r] = x.slice(0, 2 * r, 2 * r + 2).clone().requires_grad_(true);
      ys[r] = shards[r]->forward(xs[r]);
      (ys[r] * probe.slice(0, 2 * r, 2 * r + 2)).sum().backward();
    });
  }
  for (auto& t : threads) t.join();

  EXPECT_TRUE(torch::allclose(torch::cat({ys[0], ys[1]}), yw, 1e-5, 1e-5));
  EXPECT_TRUE(torch::allclose(torch::cat({xs[0].grad(), xs[1].grad()}), xw.grad(), 1e-4, 1e-5));
  EXPECT_TRUE(torch::allclose(shards[0]->weight.grad() + shards[1]->weight.grad(), whole->weight.grad(), 1e-4, 1e-4));
  EXPECT_TRUE(torch::allclose(shards[0]->bias.grad() + shards[1]->bias.grad(), whole->bias.grad(), 1e-4, 1e-4));
  for (int r = 0; r < 2; ++r) {
    EXPECT_TRUE(torch::allclose(shards[r]->running_mean, whole->running_mean, 1e-5, 1e-6)) << r;
    EXPECT_TRUE(torch::allclose(shards[r]->running_var, whole->running_var, 1e-5, 1e-6)) << r;
    EXPECT_EQ(shards[r]->num_batches_tracked.item<int64_t>(), 1);
  }
  // Per-shard statistics (no reducer) would differ: the test above can fail.
  ScopedBatchNormReducer none(nullptr);
  SyncBatchNorm3d local(3);
  EXPECT_FALSE(torch::allclose(local->forward(x.slice(0, 0, 2)), yw.slice(0, 0, 2), 1e-3, 1e-3));
}

}  // namespace
}  // namespace rayfusion
