#include "train/distributed.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdlib>
#include <functional>
#include <mutex>
#include <thread>

#include "config/config_tree.h"
#include "core/config.h"
#include "core/error.h"
#include "support/testing.h"
#include "train/launcher.h"

namespace rayfusion {
namespace {

using Clock = std::chrono::steady_clock;

// Sets environment variables for the test's lifetime, restoring them afterwards.
class ScopedEnv {
 public:
  explicit ScopedEnv(std::vector<std::pair<std::string, const char*>> vars) {
    for (const auto& [name, value] : vars) {
      const char* old = std::getenv(name.c_str());
      saved_.emplace_back(name, old ? std::optional<std::string>(old) : std::nullopt);
      if (value) setenv(name.c_str(), value, 1);
      else unsetenv(name.c_str());
    }
  }
  ~ScopedEnv() {
    for (const auto& [name, value] : saved_) {
      if (value) setenv(name.c_str(), value->c_str(), 1);
      else unsetenv(name.c_str());
    }
  }

 private:
  std::vector<std::pair<std::string, std::optional<std::string>>> saved_;
};

TEST(DistributedOptions, ReadsTheTorchrunVariablesAndNamesTheOneThatIsWrong) {
  const Config cfg = LoadConfig("", {"train.distributed.timeout_s=7"});
  {
    ScopedEnv env({{"WORLD_SIZE", nullptr}, {"RANK", nullptr}});
    const DistributedOptions o = DistributedOptions::FromEnvironment(cfg);
    EXPECT_EQ(o.world_size, 1);
    EXPECT_EQ(o.rank, 0);
  }
  {
    ScopedEnv env({{"WORLD_SIZE", "3"}, {"RANK", "2"}, {"MASTER_ADDR", "10.0.0.5"}, {"MASTER_PORT", "29511"},
                   {"LOCAL_RANK", "0"}, {"LOCAL_WORLD_SIZE", "1"}});
    const DistributedOptions o = DistributedOptions::FromEnvironment(cfg);
    EXPECT_EQ(o.world_size, 3);
    EXPECT_EQ(o.rank, 2);
    EXPECT_EQ(o.master_addr, "10.0.0.5");
    EXPECT_EQ(o.master_port, 29511);
    EXPECT_DOUBLE_EQ(o.timeout_s, 7.0);
  }
  const auto error_with = [&](std::vector<std::pair<std::string, const char*>> vars) {
    ScopedEnv env(std::move(vars));
    return testing::ErrorMessageOf([&] { DistributedOptions::FromEnvironment(cfg); });
  };
  EXPECT_NE(error_with({{"WORLD_SIZE", "2"}, {"RANK", nullptr}}).find("RANK is not"), std::string::npos);
  EXPECT_NE(error_with({{"WORLD_SIZE", "2"}, {"RANK", "2"}, {"MASTER_ADDR", "h"}, {"MASTER_PORT", "1"}}).find("RANK='2'"),
            std::string::npos);
  EXPECT_NE(error_with({{"WORLD_SIZE", "two"}}).find("WORLD_SIZE='two'"), std::string::npos);
  EXPECT_NE(error_with({{"WORLD_SIZE", "2"}, {"RANK", "0"}, {"MASTER_ADDR", nullptr}}).find("MASTER_ADDR"),
            std::string::npos);
  EXPECT_NE(error_with({{"WORLD_SIZE", "2"}, {"RANK", "0"}, {"MASTER_ADDR", "h"}, {"MASTER_PORT", "99999"}})
                .find("MASTER_PORT='99999'"),
            std::string::npos);
}

DistributedOptions Rank(int rank, int port, double timeout_s) {
  DistributedOptions o;
  o.rank = rank;
  o.world_size = 2;
  o.master_port = port;
  o.timeout_s = timeout_s;
  o.main_wait_s = timeout_s;
  return o;
}

// Runs `fn(rank)` for ranks 0 and 1 in two threads, each with its own context (its own store connection
// and Gloo pairs over the loopback, as two processes would have).
void RunTwoRanks(double timeout_s, const std::function<void(DistributedContext&)>& fn) {
  const int port = FreeLocalTcpPort();
  std::vector<std::string> errors(2);
  std::vector<std::thread> threads;
  for (int r = 0; r < 2; ++r) {
    threads.emplace_back([&, r] {
      errors[r] = testing::ErrorMessageOf([&] {
        DistributedContext context(Rank(r, port, timeout_s));
        fn(context);
      });
    });
  }
  for (auto& t : threads) t.join();
  EXPECT_EQ(errors[0], "");
  EXPECT_EQ(errors[1], "");
}

// (The ranks are threads here, and the seed is process-wide: one at a time.)
torch::nn::Linear TinyModel(int seed) {
  static std::mutex mutex;
  std::lock_guard<std::mutex> lock(mutex);
  torch::manual_seed(seed);
  return torch::nn::Linear(3, 2);
}

TEST(DistributedContext, BroadcastsWeightsAndAveragesGradientsWithTheScalars) {
  if (!DistributedAvailable()) GTEST_SKIP() << "built without Gloo";
  std::atomic<bool> main_work_done{false};
  RunTwoRanks(20.0, [&](DistributedContext& dist) {
    const int r = dist.rank();
    torch::nn::Linear model = TinyModel(10 + r);  // different weights on each rank
    EXPECT_GT(dist.MaxDifferenceFromMain(*model, true), 0.0);
    dist.BroadcastParameters(*model);
    EXPECT_EQ(dist.MaxDifferenceFromMain(*model, true), 0.0);
    const torch::Tensor reference = TinyModel(10)->weight.detach();
    EXPECT_TRUE(torch::equal(model->weight.detach(), reference)) << "rank " << r;

    // Rank r's gradient is (r + 1) * 2 everywhere: the average is 3; the bias gets no gradient.
    model->weight.mutable_grad() = torch::full_like(model->weight, 2.0 * (r + 1));
    const std::vector<double> averaged = dist.AllReduceGradients(*model, {1.0 * r, r == 1 ? 1.0 : 0.0});
    EXPECT_TRUE(torch::allclose(model->weight.grad(), torch::full_like(model->weight, 3.0)));
    EXPECT_FALSE(model->bias.grad().defined());
    ASSERT_EQ(averaged.size(), 2u);
    EXPECT_DOUBLE_EQ(averaged[0], 0.5);
    EXPECT_DOUBLE_EQ(averaged[1], 0.5) << "one rank's flag of 1 reaches every rank, averaged over the two";

    // Rank 1 waits until rank 0's own work is finished.
    dist.MainOnly(
        [&] {
          std::this_thread::sleep_for(std::chrono::milliseconds(300));
          main_work_done = true;
        },
        "test work");
    EXPECT_TRUE(main_work_done.load()) << "rank " << r;
  });
}

TEST(DistributedContext, ARankThatLeavesOrHangsFailsTheOtherWithinTheTimeout) {
  if (!DistributedAvailable()) GTEST_SKIP() << "built without Gloo";
  for (const bool leaves : {true, false}) {
    const double timeout_s = 3.0;
    const int port = FreeLocalTcpPort();
    std::string error;
    double seconds = 0;
    std::atomic<bool> rank0_done{false};
    std::thread rank1([&] {
      DistributedContext context(Rank(1, port, timeout_s));
      torch::Tensor t = torch::ones({4});
      context.AllReduceSum(t, "first all-reduce");
      // Leaves (its sockets close, as when a process dies) or stays without taking part (a hang).
      if (!leaves)
        while (!rank0_done) std::this_thread::sleep_for(std::chrono::milliseconds(10));
    });
    {
      DistributedContext context(Rank(0, port, timeout_s));
      torch::Tensor t = torch::ones({4});
      context.AllReduceSum(t, "first all-reduce");
      EXPECT_TRUE(torch::equal(t, torch::full({4}, 2.0)));
      const auto start = Clock::now();
      error = testing::ErrorMessageOf([&] {
        torch::Tensor u = torch::ones({4});
        context.AllReduceSum(u, "gradient all-reduce");
      });
      seconds = std::chrono::duration<double>(Clock::now() - start).count();
      rank0_done = true;
      rank1.join();
    }
    EXPECT_NE(error.find("rank 0 of 2: gradient all-reduce failed"), std::string::npos) << error;
    EXPECT_NE(error.find("train.distributed.timeout_s = 3"), std::string::npos) << error;
    // The bound follows the configured timeout with a margin for a loaded 2-core machine (the failure is
    // noticed at the timeout; what follows, the error's unwinding, may be slow under load).
    const double margin_s = std::max(5.0, timeout_s);
    EXPECT_LT(seconds, timeout_s + margin_s) << (leaves ? "leaving" : "hanging") << " rank: " << error;
    if (!leaves) {
      EXPECT_GT(seconds, timeout_s - 0.5) << "a hang is noticed by the timeout";
    }
  }
}

TEST(DistributedContext, AWorldOfOneIsLocalAndARankWithoutPeersTimesOut) {
  DistributedContext single(DistributedOptions{});
  torch::Tensor t = torch::ones({2});
  single.AllReduceSum(t, "x");
  EXPECT_TRUE(torch::equal(t, torch::ones({2})));
  bool ran = false;
  single.MainOnly([&] { ran = true; }, "x");
  EXPECT_TRUE(ran);
  if (!DistributedAvailable()) GTEST_SKIP() << "built without Gloo";
  // Rank 1 of 2 with nobody serving the store: a clear error once the timeout has passed.
  const auto start = Clock::now();
  const std::string error =
      testing::ErrorMessageOf([&] { DistributedContext lonely(Rank(1, FreeLocalTcpPort(), 2.0)); });
  EXPECT_NE(error.find("could not join the group at 127.0.0.1:"), std::string::npos) << error;
  EXPECT_LT(std::chrono::duration<double>(Clock::now() - start).count(), 10.0);
}

}  // namespace
}  // namespace rayfusion
