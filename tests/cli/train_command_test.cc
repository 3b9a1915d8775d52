// `rayfusion train` as separate processes of the real binary: data-parallel ranks (--nproc, and the
// RANK / WORLD_SIZE variables), a rank killed mid-run, and a run killed with SIGKILL then resumed.
#include <gtest/gtest.h>

#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <cmath>
#include <filesystem>
#include <functional>
#include <iomanip>
#include <nlohmann/json.hpp>
#include <thread>

#include "config/config_tree.h"
#include "core/config.h"
#include "core/file_util.h"
#include "core/subprocess.h"
#include "data/synthetic_generator.h"
#include "models/model_registry.h"
#include "support/cli_testing.h"
#include "support/generated_data_test.h"
#include "support/pipeline_test_dataset.h"
#include "support/testing.h"
#include "train/checkpoint.h"
#include "train/launcher.h"

namespace rayfusion {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
using nlohmann::json;

class TrainCommandTest : public testing::GeneratedDataTest<TrainCommandTest> {
 public:
  static SyntheticOptions DataOptions() { return testing::TinyTrainingOptions(5); }

 protected:
  void SetUp() override {
    ASSERT_TRUE(fs::exists(testing::RayfusionBinary()))
        << testing::RayfusionBinary() << " is missing: build the rayfusion target first";
  }

  // Tiny data, 1 thread per process, a log record every step, a checkpoint every 2.
  static std::vector<std::string> Overrides(std::vector<std::string> extra) {
    std::vector<std::string> o = {"system.log_level=info"};
    o.insert(o.end(), extra.begin(), extra.end());
    return testing::TinyTrainingOverrides(data_root(), o);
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
};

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
    EXPECT_NE(output.find(StrCat("the peer, rank ", victim, ", died")), std::string::npos) << output;
    // Within the configured timeout plus a margin that a loaded 2-core machine leaves (process exit, Gloo's
    // teardown); Finish above fails the test past timeout_s + 20.
    EXPECT_LT(seconds, timeout_s + std::max(5.0, timeout_s)) << output;
    std::cout << "rank " << victim << " killed: rank " << survivor << " exited after " << seconds << " s\n";
  }
}

// Two hosts on this machine: two network namespaces joined by a veth pair on a private /30 of their own,
// each holding one rank (`ip netns exec`), rank 0's address as MASTER_ADDR and GLOO_SOCKET_IFNAME each
// side's interface: the same commands as on two real hosts, over a real network link that can be cut.
// Needs root and iproute2; the namespaces and the link are removed in every outcome.
class TwoHosts {
 public:
  TwoHosts() {
    const std::string tag = std::to_string(::getpid() % 100000);
    for (int side = 0; side < 2; ++side) {
      ns_[side] = StrCat("rf_host", side, "_", tag);
      if_[side] = StrCat("rfv", side, "_", tag);  // <= 15 characters
      addr_[side] = StrCat("10.213.", ::getpid() % 250, ".", side + 1);
    }
    if (::geteuid() != 0) {
      error_ = "not root: creating network namespaces needs CAP_NET_ADMIN";
      return;
    }
    if (!fs::exists(kIp)) {
      error_ = StrCat(kIp, " is missing (Debian package iproute2)");
      return;
    }
    const std::vector<std::string> setup = {
        StrCat("netns add ", ns_[0]), StrCat("netns add ", ns_[1]),
        StrCat("link add ", if_[0], " type veth peer name ", if_[1]),
        StrCat("link set ", if_[0], " netns ", ns_[0]), StrCat("link set ", if_[1], " netns ", ns_[1]),
        StrCat("-n ", ns_[0], " addr add ", addr_[0], "/30 dev ", if_[0]),
        StrCat("-n ", ns_[1], " addr add ", addr_[1], "/30 dev ", if_[1]),
        StrCat("-n ", ns_[0], " link set lo up"), StrCat("-n ", ns_[1], " link set lo up"),
        StrCat("-n ", ns_[0], " link set ", if_[0], " up"), StrCat("-n ", ns_[1], " link set ", if_[1], " up")};
    for (const std::string& command : setup)
      if (!Ip(command)) {
        error_ = StrCat("`ip ", command, "` failed (network namespaces not allowed here?)");
        return;
      }
  }
  ~TwoHosts() {
    for (int side = 0; side < 2; ++side) Ip(StrCat("netns del ", ns_[side]));  // the veth ends go with them
  }
  const std::string& error() const { return error_; }
  const std::string& ns(int side) const { return ns_[side]; }
  const std::string& ifname(int side) const { return if_[side]; }
  const std::string& addr(int side) const { return addr_[side]; }
  bool SetLink(int side, bool up) { return Ip(StrCat("-n ", ns_[side], " link set ", if_[side], up ? " up" : " down")); }
  static constexpr const char* kIp = "/usr/sbin/ip";

 private:
  static bool Ip(const std::string& args) { return std::system(StrCat(kIp, " ", args, " >/dev/null 2>&1").c_str()) == 0; }
  std::string ns_[2], if_[2], addr_[2], error_;
};

// The two-host run (a) ends at the one-host two-rank run's weights; (b) cutting the link mid-run makes both
// ranks exit with an error naming the collective and the peer within the timeout and a margin, and rank 0's
// last.pt loads; (c) both ranks resumed over the link again reach the uninterrupted run's weights.
TEST_F(TrainCommandTest, TwoHostsOverAVethLinkTrainAsOneHostAndSurviveTheLinkGoingDown) {
  TwoHosts hosts;
  if (!hosts.error().empty()) GTEST_SKIP() << "two-host test skipped: " << hosts.error();
  testing::TempDir dir;
  const double timeout_s = 8;
  const std::vector<std::string> common = {"train.batch_size=2", "train.max_steps=12", "train.checkpoint_every_steps=2",
                                           "train.distributed.timeout_s=8"};
  // Rank r of a two-host run in its namespace.
  auto start_on_host = [&](const std::vector<std::string>& train_args, int r, const fs::path& log, const std::string& port) {
    SubprocessOptions o;
    o.argv = {TwoHosts::kIp, "netns", "exec", hosts.ns(r), testing::RayfusionBinary()};
    o.argv.insert(o.argv.end(), train_args.begin(), train_args.end());
    o.env = {{"RANK", std::to_string(r)}, {"WORLD_SIZE", "2"}, {"MASTER_ADDR", hosts.addr(0)},
             {"MASTER_PORT", port}, {"GLOO_SOCKET_IFNAME", hosts.ifname(r)}};
    o.output_path = log.string();
    return std::make_unique<Subprocess>(o);
  };
  auto run_two_hosts = [&](const std::vector<std::string>& train_args, const std::string& name, const std::string& port) {
    std::vector<std::unique_ptr<Subprocess>> ranks;
    for (int r = 0; r < 2; ++r) ranks.push_back(start_on_host(train_args, r, dir / StrCat(name, r, ".txt"), port));
    return ranks;
  };

  // (a) One host, two ranks on 127.0.0.1, against two hosts over the link.
  std::vector<std::string> one_host = TrainArgs(dir / "one_host", common);
  one_host.insert(one_host.begin() + 1, {"--nproc", "2"});
  auto local = Start(one_host, dir / "one_host.txt");
  ASSERT_TRUE(Finish(*local, dir / "one_host.txt", 180).ok()) << Output(dir / "one_host.txt");
  {
    auto ranks = run_two_hosts(TrainArgs(dir / "two_hosts", common), "two_hosts", "29517");
    for (int r = 0; r < 2; ++r) {
      const fs::path log = dir / StrCat("two_hosts", r, ".txt");
      ASSERT_TRUE(Finish(*ranks[r], log, 180).ok()) << Output(log);
    }
  }
  EXPECT_NE(Output(dir / "two_hosts0.txt").find(StrCat("joined the Gloo group at ", hosts.addr(0), ":29517")),
            std::string::npos)
      << Output(dir / "two_hosts0.txt");
  const auto uninterrupted = Weights(dir / "two_hosts" / "checkpoints" / "last.pt");
  const double hosts_vs_local = MaxDifference(Weights(dir / "one_host" / "checkpoints" / "last.pt"), uninterrupted);
  EXPECT_LT(hosts_vs_local, 1e-5) << "two hosts against one host with two ranks, 12 steps";

  // (b) The link goes down after a few steps: both ranks notice within the timeout.
  auto ranks = run_two_hosts(TrainArgs(dir / "cut", common), "cut", "29518");
  ASSERT_TRUE(WaitUntil([&] { return Records(dir / "cut", "train").size() >= 3; }, 90)) << Output(dir / "cut0.txt");
  ASSERT_FALSE(ranks[0]->Poll()) << "the run ended before the link was cut: make it longer";
  ASSERT_TRUE(hosts.SetLink(1, false));
  const auto cut_at = Clock::now();
  for (int r = 0; r < 2; ++r) {
    const fs::path log = dir / StrCat("cut", r, ".txt");
    const ExitStatus status = Finish(*ranks[r], log, timeout_s + 60);
    const double seconds = std::chrono::duration<double>(Clock::now() - cut_at).count();
    const std::string output = Output(log);
    EXPECT_EQ(status.signal, 0) << output;
    EXPECT_NE(status.code, 0) << output;
    EXPECT_NE(output.find(StrCat("error: distributed: rank ", r, " of 2")), std::string::npos) << output;
    EXPECT_NE(output.find("all-reduce"), std::string::npos) << "the collective: " << output;
    EXPECT_NE(output.find(StrCat("the peer, rank ", 1 - r)), std::string::npos) << "the peer: " << output;
    EXPECT_LT(seconds, 2 * timeout_s + std::max(10.0, timeout_s)) << output;
    std::cout << "link down: rank " << r << " exited after " << seconds << " s\n";
  }
  const fs::path cut_last = dir / "cut" / "checkpoints" / "last.pt";
  const int64_t cut_step = ReadCheckpointInfo(cut_last.string()).progress.step;
  EXPECT_GE(cut_step, 2);
  EXPECT_LT(cut_step, 12);
  EXPECT_FALSE(Weights(cut_last).empty()) << "rank 0's last.pt loads";

  // (c) The link back up, both ranks resumed: the uninterrupted run's weights.
  ASSERT_TRUE(hosts.SetLink(1, true));
  {
    auto resumed = run_two_hosts({"train", "--resume", (dir / "cut").string()}, "resume", "29519");
    for (int r = 0; r < 2; ++r) {
      const fs::path log = dir / StrCat("resume", r, ".txt");
      ASSERT_TRUE(Finish(*resumed[r], log, 180).ok()) << Output(log);
    }
  }
  EXPECT_NE(Output(dir / "resume0.txt").find(StrCat("step ", cut_step)), std::string::npos) << Output(dir / "resume0.txt");
  const double resumed_vs_uninterrupted = MaxDifference(Weights(cut_last), uninterrupted);
  EXPECT_LT(resumed_vs_uninterrupted, 1e-5);
  std::cout << "two hosts vs one host: max |dw| = " << hosts_vs_local << "; link cut at step " << cut_step
            << ", resumed: max |dw| = " << resumed_vs_uninterrupted << "\n";
}

// Kill -9 at the moments that matter: inside the first checkpoint write (no checkpoint yet), inside a later
// last.pt write, inside a step snapshot's copy and inside a validation pass. Each time: no file under a
// checkpoint's name is partial (every *.pt there loads), the resume starts, and it ends at the weights of
// the uninterrupted run bit for bit.
TEST_F(TrainCommandTest, KilledInsideACheckpointWriteASnapshotOrAValidationResumesToTheSameWeights) {
  testing::TempDir dir;
  const std::vector<std::string> common = {"train.batch_size=2", "train.max_steps=8", "train.checkpoint_every_steps=2",
                                           "train.val_every_steps=4", "train.val_max_frames=4"};
  auto full = Start(TrainArgs(dir / "full", common), dir / "full.txt");
  ASSERT_TRUE(Finish(*full, dir / "full.txt", 180).ok()) << Output(dir / "full.txt");
  const auto reference = Weights(dir / "full" / "checkpoints" / "last.pt");

  // A hidden temporary file of the atomic writer (core/atomic_file.h) named after `stem` in `folder`.
  auto writing = [](const fs::path& folder, const std::string& stem) {
    std::error_code ec;
    for (const auto& e : fs::directory_iterator(folder, ec)) {
      const std::string name = e.path().filename().string();
      if (name.rfind("." + stem, 0) == 0 && name.find(".tmp") != std::string::npos) return true;
    }
    return false;
  };
  struct Moment {
    std::string name;
    std::function<bool(const fs::path& run)> now;  // true at the moment to kill
  };
  const std::vector<Moment> moments = {
      {"first last.pt write", [&](const fs::path& run) { return writing(run / "checkpoints", "last"); }},
      {"later last.pt write",
       [&](const fs::path& run) { return fs::exists(run / "checkpoints" / "step_2.pt") && writing(run / "checkpoints", "last"); }},
      {"step snapshot", [&](const fs::path& run) { return writing(run / "checkpoints", "step_"); }},
      // The log hook writes step 4's record just before the validation hook runs that step's validation.
      {"validation pass", [&](const fs::path& run) { return Records(run, "train").size() >= 4; }}};
  for (size_t m = 0; m < moments.size(); ++m) {
    const Moment& moment = moments[m];
    const fs::path run = dir / StrCat("run", m);
    // The writes take milliseconds: poll without sleeping, and try again when the run slipped past.
    bool caught = false;
    for (int attempt = 0; attempt < 5 && !caught; ++attempt) {
      fs::remove_all(run);
      auto victim = Start(TrainArgs(run, common), dir / StrCat("run", m, ".txt"));
      while (!victim->Poll() && !(caught = moment.now(run))) {
      }
      victim->Signal(SIGKILL);
      Finish(*victim, dir / StrCat("run", m, ".txt"), 30);
    }
    ASSERT_TRUE(caught) << moment.name << ": the run never was at that moment when polled (5 tries)";
    // No partial file under a checkpoint's name.
    for (const auto& e : fs::directory_iterator(run / "checkpoints")) {
      const std::string name = e.path().filename().string();
      if (name[0] == '.') continue;  // a temporary file: never read as a checkpoint
      EXPECT_NO_THROW(ReadCheckpointInfo(e.path().string())) << moment.name << ": " << name << " is partial";
    }
    const int64_t from = fs::exists(run / "checkpoints" / "last.pt")
                             ? ReadCheckpointInfo((run / "checkpoints" / "last.pt").string()).progress.step
                             : 0;
    auto resumed = Start({"train", "--resume", run.string()}, dir / StrCat("resume", m, ".txt"));
    ASSERT_TRUE(Finish(*resumed, dir / StrCat("resume", m, ".txt"), 180).ok())
        << moment.name << ":\n" << Output(dir / StrCat("resume", m, ".txt"));
    EXPECT_EQ(Records(run, "train").size(), 8u) << moment.name << ": each step logged once";
    const double difference = MaxDifference(reference, Weights(run / "checkpoints" / "last.pt"));
    EXPECT_EQ(difference, 0.0) << moment.name << ": resumed from step " << from;
    std::cout << "killed in the " << moment.name << ", resumed from step " << from << ": max |dw| = " << difference << "\n";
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
