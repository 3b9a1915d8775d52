// `rayfusion train` as separate processes of the real binary: data-parallel ranks (--nproc, and the
// RANK / WORLD_SIZE variables), a rank killed mid-run, and a run killed with SIGKILL then resumed.
#include <gtest/gtest.h>

#include <signal.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <iomanip>
#include <nlohmann/json.hpp>
#include <thread>

#include "core/config.h"
#include "core/file_util.h"
#include "core/subprocess.h"
#include "data/synthetic_generator.h"
#include "models/model_registry.h"
#include "support/cli_testing.h"
#include "support/pipeline_test_dataset.h"
#include "support/testing.h"
#include "train/checkpoint.h"
#include "train/config_tree.h"
#include "train/launcher.h"

namespace rayfusion {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
using nlohmann::json;

class TrainCommandTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    data_ = new testing::TempDir();
    SyntheticOptions o = testing::TinySyntheticOptions(2, 1, 0, 5);
    o.num_objects = 3;
    GenerateSyntheticDataset(o, data_->path());
  }
  static void TearDownTestSuite() { delete data_; }

  void SetUp() override {
    ASSERT_TRUE(fs::exists(testing::RayfusionBinary()))
        << testing::RayfusionBinary() << " is missing: build the rayfusion target first";
  }

  // Tiny data, 1 thread per process, a log record every step, a checkpoint every 2.
  static std::vector<std::string> Overrides(std::vector<std::string> extra) {
    std::vector<std::string> o = {"data.name=scannet",
                                  "data.root=" + data_->path().string(),
                                  "data.train_split=scannetv2_train.txt",
                                  "data.val_split=scannetv2_val.txt",
                                  "data.sparse.num_points=40",
                                  "data.clip.length=2",
                                  "data.clip.stride=1",
                                  "data.loader.num_workers=1",
                                  "model.depth_max_m=8",
                                  "model.spn.iterations=2",
                                  "system.threads=1",
                                  "train.log_every_steps=1",
                                  "train.val_every_steps=0",
                                  "train.val_max_frames=2",
                                  "train.checkpoint_every_steps=2",
                                  "system.log_level=info"};
    o.insert(o.end(), extra.begin(), extra.end());
    return o;
  }

  // Starts `rayfusion ARGS...` with its output in `log_file`.
  static std::unique_ptr<Subprocess> Start(std::vector<std::string> args, const fs::path& log_file,
                                           std::vector<std::pair<std::string, std::string>> env = {}) {
    SubprocessOptions o;
    o.argv = {testing::RayfusionBinary()};
    o.argv.insert(o.argv.end(), args.begin(), args.end());
    o.env = std::move(env);
    o.output_path = log_file.string();
    return std::make_unique<Subprocess>(o);
  }

  static std::vector<std::string> TrainArgs(const fs::path& run, std::vector<std::string> extra) {
    std::vector<std::string> args = {"train", "--output", run.string()};
    const auto o = Overrides(std::move(extra));
    args.insert(args.end(), o.begin(), o.end());
    return args;
  }

  // Waits for the process; fails the test (with its output) when it runs past `timeout_s`.
  static ExitStatus Finish(Subprocess& p, const fs::path& log_file, double timeout_s) {
    const auto status = p.WaitFor(timeout_s);
    if (!status) {
      p.Signal(SIGKILL);
      p.WaitFor(-1);
      ADD_FAILURE() << "still running after " << timeout_s << " s:\n" << Output(log_file);
      return ExitStatus{-1, SIGKILL};
    }
    return *status;
  }

  static std::string Output(const fs::path& log_file) {
    return fs::exists(log_file) ? ReadTextFile(log_file) : std::string("(no output)");
  }

  static std::vector<json> Records(const fs::path& run, const std::string& type) {
    std::vector<json> out;
    if (!fs::exists(run / "log.jsonl")) return out;
    for (const auto& line : ReadLines(run / "log.jsonl")) {
      try {
        const json r = json::parse(line);
        if (r.value("type", "") == type) out.push_back(r);
      } catch (const json::exception&) {
        // A line being written right now.
      }
    }
    return out;
  }

  static std::vector<torch::Tensor> Weights(const fs::path& checkpoint) {
    const Config cfg = LoadConfig("", Overrides({}));
    DepthVideoModel model = BuildModel(cfg);
    LoadCheckpoint(checkpoint.string(), *model, nullptr, false);
    std::vector<torch::Tensor> w;
    for (const auto& p : model->parameters()) w.push_back(p.detach().clone());
    for (const auto& b : model->buffers()) w.push_back(b.detach().clone().to(torch::kDouble));
    return w;
  }

  static double MaxDifference(const std::vector<torch::Tensor>& a, const std::vector<torch::Tensor>& b) {
    EXPECT_EQ(a.size(), b.size());
    double worst = 0;
    for (size_t i = 0; i < std::min(a.size(), b.size()); ++i)
      worst = std::max(worst, (a[i].to(torch::kDouble) - b[i].to(torch::kDouble)).abs().max().item<double>());
    return worst;
  }

  // Polls `condition` every 10 ms for up to `timeout_s`.
  static bool WaitUntil(const std::function<bool()>& condition, double timeout_s) {
    const auto deadline = Clock::now() + std::chrono::duration<double>(timeout_s);
    while (Clock::now() < deadline) {
      if (condition()) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    return condition();
  }

  static testing::TempDir* data_;
};
testing::TempDir* TrainCommandTest::data_ = nullptr;

// Two ranks with one clip each train exactly like one process with both clips: synchronous BatchNorm
// makes the batch statistics those of the combined batch, and the synthetic ground truth is dense, so
// the mean of the two ranks' losses is the loss of the combined batch.
TEST_F(TrainCommandTest, TwoRanksMatchOneProcessOnTheCombinedBatch) {
  testing::TempDir dir;
  const std::vector<std::string> common = {"train.batch_size=2", "train.max_steps=2",
                                           "train.distributed.sync_batchnorm=true", "train.distributed.timeout_s=20"};
  auto single = Start(TrainArgs(dir / "single", common), dir / "single.txt");
  ASSERT_TRUE(Finish(*single, dir / "single.txt", 120).ok()) << Output(dir / "single.txt");

  std::vector<std::string> args = TrainArgs(dir / "ddp", common);
  args.insert(args.begin() + 1, {"--nproc", "2"});
  auto ddp = Start(args, dir / "ddp.txt");
  const ExitStatus status = Finish(*ddp, dir / "ddp.txt", 120);
  const std::string output = Output(dir / "ddp.txt");
  ASSERT_TRUE(status.ok()) << status.Describe() << "\n" << output;
  EXPECT_EQ(output.find("rank 1 of 2 joined"), std::string::npos) << "rank 1 logs only warnings:\n" << output;
  EXPECT_NE(output.find("rank 0 of 2 joined"), std::string::npos) << output;
  EXPECT_NE(output.find("steps: 2"), std::string::npos) << "rank 0 prints the summary:\n" << output;

  // Rank 0 alone wrote the run folder: each step logged once.
  EXPECT_EQ(Records(dir / "ddp", "train").size(), 2u);
  const auto check = Records(dir / "ddp", "distributed");
  ASSERT_EQ(check.size(), 1u) << "the end-of-run comparison of the ranks' weights";
  EXPECT_EQ(check[0]["world_size"], 2);
  EXPECT_EQ(check[0]["max_weight_difference"].get<double>(), 0.0) << "rank 1's weights and buffers equal rank 0's";

  // Adam's first steps move every weight by about +-lr whatever the gradient's size, so a weight whose
  // gradient is at float-noise level may step either way: compare the L2 norm of the difference with
  // that of the training's change (and the buffers, BatchNorm statistics, element-wise).
  const Config cfg = LoadConfig("", Overrides({}));
  torch::manual_seed(static_cast<uint64_t>(cfg.GetInt("system.seed")));
  DepthVideoModel initial = BuildModel(cfg);
  const auto ws = Weights(dir / "single" / "checkpoints" / "last.pt");
  const auto wd = Weights(dir / "ddp" / "checkpoints" / "last.pt");
  const size_t num_params = initial->parameters().size();
  double diff2 = 0, change2 = 0;
  for (size_t i = 0; i < num_params; ++i) {
    diff2 += (ws[i] - wd[i]).to(torch::kDouble).pow(2).sum().item<double>();
    change2 += (ws[i] - initial->parameters()[i].detach()).to(torch::kDouble).pow(2).sum().item<double>();
  }
  const double buffer_difference = MaxDifference(std::vector<torch::Tensor>(ws.begin() + num_params, ws.end()),
                                                 std::vector<torch::Tensor>(wd.begin() + num_params, wd.end()));
  std::cout << std::setprecision(8) << "|w_single - w_2ranks| = " << std::sqrt(diff2)
            << ", |w_single - w_initial| = " << std::sqrt(change2)
            << ", max BatchNorm buffer difference = " << buffer_difference << "\n";
  EXPECT_GT(std::sqrt(change2), 1e-2) << "the runs trained";
  // Measured here: 2 % after 2 steps. After 1 step the difference (0.0021) is that of one process run
  // with 1 thread against 2 threads (0.0025): float rounding, which Adam's sign-like steps then amplify.
  EXPECT_LT(std::sqrt(diff2), 5e-2 * std::sqrt(change2));
  EXPECT_LT(buffer_difference, 1e-3);
  // Per-step losses agree too.
  const auto ls = Records(dir / "single", "train"), ld = Records(dir / "ddp", "train");
  ASSERT_EQ(ls.size(), ld.size());
  for (size_t i = 0; i < ls.size(); ++i) {
    std::cout << "step " << i + 1 << " loss: 1 process " << ls[i]["loss"].get<double>() << ", 2 ranks "
              << ld[i]["loss"].get<double>() << "\n";
    // Step 1 from the same weights: the same forward up to rounding; step 2 after one averaged update, in
    // which the fusion gate's 32 channels (model.fusion.gated, from 0) each step by about +-lr too: a channel
    // whose gradient is at noise level steps either way and moves the fused frames' loss (measured 2.6e-5).
    EXPECT_NEAR(ls[i]["loss"].get<double>(), ld[i]["loss"].get<double>(), (i == 0 ? 1e-6 : 5e-5) * ls[i]["loss"].get<double>())
        << "step " << i + 1;
  }
}

// Ranks started by hand (the several-hosts path): killing one with SIGKILL mid-run makes the other exit
// with a clear error within train.distributed.timeout_s, whichever rank dies.
TEST_F(TrainCommandTest, ARankKilledMidRunMakesTheOtherExitWithAClearError) {
  for (const int victim : {1, 0}) {
    testing::TempDir dir;
    const double timeout_s = 8;
    const std::vector<std::string> args = TrainArgs(
        dir / "run", {"train.batch_size=2", "train.max_steps=1000", "train.distributed.timeout_s=8",
                      "train.checkpoint_every_steps=1000"});
    const std::string port = std::to_string(FreeLocalTcpPort());
    std::vector<std::unique_ptr<Subprocess>> ranks;
    for (int r = 0; r < 2; ++r)
      ranks.push_back(Start(args, dir / StrCat("rank", r, ".txt"),
                            {{"RANK", std::to_string(r)}, {"WORLD_SIZE", "2"}, {"MASTER_ADDR", "127.0.0.1"}, {"MASTER_PORT", port}}));
    ASSERT_TRUE(WaitUntil([&] { return Records(dir / "run", "train").size() >= 2; }, 60))
        << Output(dir / "rank0.txt") << Output(dir / "rank1.txt");
    ranks[victim]->Signal(SIGKILL);
    const auto killed_at = Clock::now();
    const int survivor = 1 - victim;
    const ExitStatus status = Finish(*ranks[survivor], dir / StrCat("rank", survivor, ".txt"), timeout_s + 20);
    const double seconds = std::chrono::duration<double>(Clock::now() - killed_at).count();
    const std::string output = Output(dir / StrCat("rank", survivor, ".txt"));
    EXPECT_EQ(status.signal, 0) << output;
    EXPECT_EQ(status.code, 1) << output;
    EXPECT_NE(output.find(StrCat("error: distributed: rank ", survivor, " of 2")), std::string::npos) << output;
    EXPECT_NE(output.find("another rank died"), std::string::npos) << output;
    // Within the configured timeout plus a margin that a loaded 2-core machine leaves (process exit, Gloo's
    // teardown); Finish above fails the test past timeout_s + 20.
    EXPECT_LT(seconds, timeout_s + std::max(5.0, timeout_s)) << output;
    std::cout << "rank " << victim << " killed: rank " << survivor << " exited after " << seconds << " s\n";
  }
}

// A run killed with SIGKILL (after at least one checkpoint) and resumed loses only the steps since its
// last checkpoint and ends at the weights of an uninterrupted run.
TEST_F(TrainCommandTest, RunKilledWithSigkillResumesToTheUninterruptedWeights) {
  testing::TempDir dir;
  const std::vector<std::string> common = {"train.batch_size=2", "train.max_steps=8", "train.checkpoint_every_steps=2"};
  auto full = Start(TrainArgs(dir / "full", common), dir / "full.txt");
  ASSERT_TRUE(Finish(*full, dir / "full.txt", 120).ok()) << Output(dir / "full.txt");

  auto victim = Start(TrainArgs(dir / "run", common), dir / "run.txt");
  // Kill it right after a train record past the first checkpoint (step 2) has been logged.
  ASSERT_TRUE(WaitUntil([&] { return Records(dir / "run", "train").size() >= 3; }, 60)) << Output(dir / "run.txt");
  ASSERT_FALSE(victim->Poll()) << "the run ended before it could be killed: make it longer";
  victim->Signal(SIGKILL);
  const ExitStatus killed = Finish(*victim, dir / "run.txt", 30);
  EXPECT_EQ(killed.signal, SIGKILL);
  const int64_t logged = static_cast<int64_t>(Records(dir / "run", "train").size());
  const int64_t checkpoint_step = ReadCheckpointInfo((dir / "run" / "checkpoints" / "last.pt").string()).progress.step;
  EXPECT_GE(checkpoint_step, 2);
  // At most the steps since the last checkpoint are lost (the one in progress may have been logged).
  EXPECT_GE(checkpoint_step, (logged / 2) * 2 - 2) << logged << " steps logged";
  EXPECT_LE(checkpoint_step, logged);

  auto resumed = Start({"train", "--resume", (dir / "run").string()}, dir / "resume.txt");
  ASSERT_TRUE(Finish(*resumed, dir / "resume.txt", 120).ok()) << Output(dir / "resume.txt");
  EXPECT_NE(Output(dir / "resume.txt").find(StrCat("step ", checkpoint_step)), std::string::npos);
  EXPECT_EQ(Records(dir / "run", "train").size(), 8u) << "each step logged once";
  const double difference = MaxDifference(Weights(dir / "full" / "checkpoints" / "last.pt"),
                                          Weights(dir / "run" / "checkpoints" / "last.pt"));
  EXPECT_LT(difference, 1e-5);
  std::cout << "killed after " << logged << " logged steps, resumed from step " << checkpoint_step
            << "; max |w_resumed - w_uninterrupted| = " << difference << "\n";
}

// A finished run resumed as it is trains nothing and says how to go on; --more-steps / --more-seconds extend
// its budget from what its last checkpoint has done.
TEST_F(TrainCommandTest, ResumingAFinishedRunSaysSoAndMoreTrainsOn) {
  testing::TempDir dir;
  auto first = Start(TrainArgs(dir / "run", {"train.max_steps=2"}), dir / "first.txt");
  ASSERT_TRUE(Finish(*first, dir / "first.txt", 120).ok()) << Output(dir / "first.txt");
  const fs::path last = dir / "run" / "checkpoints" / "last.pt";
  ASSERT_EQ(ReadCheckpointInfo(last.string()).progress.step, 2);

  auto again = Start({"train", "--resume", (dir / "run").string()}, dir / "again.txt");
  ASSERT_TRUE(Finish(*again, dir / "again.txt", 120).ok()) << Output(dir / "again.txt");
  EXPECT_NE(Output(dir / "again.txt").find("already trained its budget"), std::string::npos) << Output(dir / "again.txt");
  EXPECT_NE(Output(dir / "again.txt").find("--more-seconds S or --more-steps N"), std::string::npos);
  EXPECT_EQ(ReadCheckpointInfo(last.string()).progress.step, 2);

  auto more = Start({"train", "--resume", (dir / "run").string(), "--more-steps", "2"}, dir / "more.txt");
  ASSERT_TRUE(Finish(*more, dir / "more.txt", 120).ok()) << Output(dir / "more.txt");
  EXPECT_NE(Output(dir / "more.txt").find("2 steps trained; train.max_steps = 4 (2 more)"), std::string::npos)
      << Output(dir / "more.txt");
  EXPECT_EQ(Output(dir / "more.txt").find("already trained its budget"), std::string::npos);
  EXPECT_EQ(ReadCheckpointInfo(last.string()).progress.step, 4);
  EXPECT_EQ(Records(dir / "run", "train").size(), 4u) << "each step logged once";

  // --more-seconds sets the time budget from the run's elapsed training time (the step budget still holds).
  const double elapsed_s = ReadCheckpointInfo(last.string()).progress.elapsed_s;
  auto seconds = Start({"train", "--resume", (dir / "run").string(), "--more-seconds", "30"}, dir / "seconds.txt");
  ASSERT_TRUE(Finish(*seconds, dir / "seconds.txt", 120).ok()) << Output(dir / "seconds.txt");
  EXPECT_NE(Output(dir / "seconds.txt").find(StrCat("train.max_time_s = ", static_cast<int64_t>(std::lround(elapsed_s + 30)))),
            std::string::npos)
      << Output(dir / "seconds.txt");

  // Without --resume they are refused.
  auto refused = Start({"train", "--output", (dir / "other").string(), "--more-steps", "2"}, dir / "refused.txt");
  const ExitStatus r = Finish(*refused, dir / "refused.txt", 60);
  EXPECT_NE(r.code, 0);
  EXPECT_NE(Output(dir / "refused.txt").find("use them with --resume RUN_DIR"), std::string::npos) << Output(dir / "refused.txt");
}

}  // namespace
}  // namespace rayfusion
