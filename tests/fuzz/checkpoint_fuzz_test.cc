// The checkpoint loader under fuzzing: a valid checkpoint (weights, optimiser state, progress, RNG state,
// config) truncated, with random or flipped bytes, replaced by other files, a checkpoint of another variant or
// config, and hand-made archives whose entries have absurd shapes or the wrong types. Each case is loaded the
// way eval / infer / export do (embedded config, strict weights) and the way `train --resume` does (optimiser
// and RNG state too); a sample also by `rayfusion export` in a child process.
#include <gtest/gtest.h>

#include <ATen/CPUGeneratorImpl.h>

#include <fstream>

#include "cli/command.h"
#include "core/config.h"
#include "core/error.h"
#include "fuzz_harness.h"
#include "models/model_registry.h"
#include "support/testing.h"
#include "train/checkpoint.h"
#include "config/config_tree.h"

namespace rayfusion::fuzz {
namespace {

const std::vector<std::string> kModelOverrides = {"model.spn.iterations=2"};

std::string ReadBytes(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

void WriteBytes(const fs::path& path, const std::string& bytes) {
  fs::remove_all(path);
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

// A model of `variant` with an optimiser state (one step on zero gradients), saved with its config.
struct Saved {
  Config cfg;
  DepthVideoModel model{nullptr};
};

Saved MakeModel(const std::string& variant, std::vector<std::string> extra = {}) {
  std::vector<std::string> overrides = kModelOverrides;
  overrides.push_back("model.name=" + variant);
  overrides.insert(overrides.end(), extra.begin(), extra.end());
  Saved s{LoadConfig("", overrides), nullptr};
  torch::manual_seed(3);
  s.model = BuildModel(s.cfg);
  return s;
}

void SaveWithOptimizer(const Saved& s, const fs::path& path) {
  torch::optim::AdamW optimizer(s.model->parameters(), torch::optim::AdamWOptions(1e-3));
  for (auto& p : s.model->parameters()) p.mutable_grad() = torch::zeros_like(p);
  optimizer.step();
  TrainingProgress progress;
  progress.step = 7;
  SaveCheckpoint(path.string(), *s.model, s.model->Name(), &optimizer, progress, s.cfg.ToYaml(false));
}

// An archive with SaveCheckpoint's entries, each of which a case may replace.
struct ArchiveParts {
  c10::IValue format_version{int64_t{1}};
  c10::IValue model_name;
  c10::IValue config;
  torch::Tensor progress = torch::tensor({0.0, 7.0, 0.0, -1.0, 1e-3}, torch::kFloat64);
  torch::Tensor rng_state;
  bool progress_as_string = false;
  bool model_as_tensor = false;
};

void WriteArchive(const Saved& s, const ArchiveParts& parts, const fs::path& path) {
  torch::serialize::OutputArchive archive;
  archive.write("format_version", parts.format_version);
  archive.write("model_name", parts.model_name.isNone() ? c10::IValue(s.model->Name()) : parts.model_name);
  archive.write("config", parts.config.isNone() ? c10::IValue(s.cfg.ToYaml(false)) : parts.config);
  if (parts.progress_as_string) {
    archive.write("progress", c10::IValue(std::string("seven steps")));
  } else {
    archive.write("progress", parts.progress);
  }
  if (parts.model_as_tensor) {
    archive.write("model", torch::zeros({3}));
  } else {
    torch::serialize::OutputArchive model_archive;
    s.model->save(model_archive);
    archive.write("model", model_archive);
  }
  if (parts.rng_state.defined()) {
    archive.write("rng_state", parts.rng_state);
  } else {
    auto gen = at::detail::getDefaultCPUGenerator();
    std::lock_guard<std::mutex> lock(gen.mutex());
    archive.write("rng_state", gen.get_state());
  }
  archive.save_to(path.string());
}

// What eval / infer / export do with --checkpoint, then what `train --resume` does.
std::vector<std::string> LoadLikeTheCommands(const fs::path& path) {
  cli::ConfigOptions options;
  const Config cfg = cli::ResolveConfigWithCheckpoint(options, path.string());
  cli::LoadModelFromCheckpoint(cfg, path.string());
  DepthVideoModel model = BuildModel(cfg);
  torch::optim::AdamW optimizer(model->parameters(), torch::optim::AdamWOptions(1e-3));
  LoadCheckpoint(path.string(), *model, &optimizer, /*restore_rng=*/true);
  return {};
}

std::vector<std::string> LoadAsTheUserAsks(const fs::path& path, const std::vector<std::string>& overrides) {
  cli::ConfigOptions options;
  options.overrides = overrides;
  const Config cfg = cli::ResolveConfigWithCheckpoint(options, path.string());
  cli::LoadModelFromCheckpoint(cfg, path.string());
  return {};
}

TEST(CheckpointFuzz, EveryMutationIsAnErrorNamingTheCheckpoint) {
  testing::TempDir dir;
  const fs::path pristine = dir / "pristine";
  fs::create_directories(pristine);
  const Saved full = MakeModel("rayfusion");
  SaveWithOptimizer(full, pristine / "full.pt");
  const Saved no_spn = MakeModel("rayfusion_no_spn");
  SaveWithOptimizer(no_spn, pristine / "no_spn.pt");
  const std::string bytes = ReadBytes(pristine / "full.pt");

  const fs::path root = dir / "case";
  const fs::path rel = "checkpoints/last.pt";
  std::vector<Case> cases;
  std::vector<std::function<std::vector<std::string>(const fs::path&)>> loaders;
  std::vector<bool> as_the_commands;  // loaded as eval / infer / export do (a `rayfusion export` child does the same)
  auto add = [&](const std::string& what, std::function<void(const fs::path&)> make, bool may_stay_valid = false,
                 std::function<std::vector<std::string>(const fs::path&)> load = {}) {
    Case c;
    c.name = "last.pt: " + what;
    c.rel = rel;
    c.apply = [make, rel](const fs::path& r) {
      fs::create_directories((r / rel).parent_path());
      make(r / rel);
    };
    c.may_stay_valid = may_stay_valid;
    cases.push_back(std::move(c));
    as_the_commands.push_back(!load);
    loaders.push_back(load ? std::move(load) : std::function<std::vector<std::string>(const fs::path&)>(LoadLikeTheCommands));
  };
  auto bytes_case = [&](const std::string& what, const std::string& b, bool may_stay_valid = false) {
    add(what, [b](const fs::path& p) { WriteBytes(p, b); }, may_stay_valid);
  };

  // Cut short.
  for (size_t n : {size_t{0}, size_t{3}, size_t{100}, bytes.size() / 3, bytes.size() * 2 / 3, bytes.size() - 30, bytes.size() - 1})
    bytes_case(StrCat("truncated to ", n, " of ", bytes.size(), " bytes"), bytes.substr(0, n));
  // Changed bytes in each part of the zip: the first local header, the pickled entries, tensor data, the
  // central directory at the end.
  Rng rng(0xc4e7);
  const size_t pickle = bytes.find("data.pkl");
  const std::vector<std::pair<std::string, std::pair<size_t, size_t>>> regions = {
      {"the first local header", {0, 64}},
      {"the pickled entries", {pickle == std::string::npos ? 64 : pickle, (pickle == std::string::npos ? 64 : pickle) + 600}},
      {"the tensor data", {bytes.size() / 4, bytes.size() * 3 / 4}},
      {"the central directory", {bytes.size() - 2048, bytes.size()}}};
  for (const auto& [where, span] : regions) {
    for (int k = 0; k < 3; ++k) {
      std::string changed = bytes;
      for (int n = 0; n < 8; ++n)
        changed[span.first + rng.Below(span.second - span.first)] ^= static_cast<char>(1 + rng.Below(255));
      // Changed record bytes fail the zip's CRC-32; but the reader goes by the central directory, so most
      // fields of a local header (time, version, its copy of the CRC) are never read: changing them may leave
      // a checkpoint that loads exactly as before.
      bytes_case(StrCat("random bytes in ", where, " (", k + 1, ")"), changed, where == "the first local header");
    }
  }
  {
    std::string changed = bytes;
    changed[1] = 'X';  // "PK" signature
    bytes_case("zip signature flipped", changed);
  }
  bytes_case("a png instead", std::string("\x89PNG\r\n\x1a\n", 8) + std::string(200, '\0'));
  bytes_case("a text file instead", "model: rayfusion\nweights: none\n");
  bytes_case("random bytes instead", [&] {
    std::string r(5000, '\0');
    for (char& ch : r) ch = static_cast<char>(rng.Below(256));
    return r;
  }());
  add("a folder instead", [](const fs::path& p) {
    fs::create_directories(p);
    WriteBytes(p / "data.pkl", "x");
  });
  add("missing", [](const fs::path&) {});

  // Another variant or config than the one asked for.
  const fs::path no_spn_file = pristine / "no_spn.pt";
  add("a rayfusion_no_spn checkpoint loaded as rayfusion",
      [no_spn_file](const fs::path& p) { fs::copy_file(no_spn_file, p); }, false,
      [](const fs::path& p) { return LoadAsTheUserAsks(p, {"model.name=rayfusion"}); });
  const fs::path full_file = pristine / "full.pt";
  add("a checkpoint with 52 NLSPN channels loaded with 40",
      [full_file](const fs::path& p) { fs::copy_file(full_file, p); }, false,
      [](const fs::path& p) { return LoadAsTheUserAsks(p, {"model.spn.channels=40"}); });
  add("the optimiser state of another variant", [&](const fs::path& p) {
    // Weights of rayfusion with the optimiser state of rayfusion_no_spn.
    torch::serialize::InputArchive other;
    other.load_from(no_spn_file.string());
    torch::serialize::InputArchive other_optimizer;
    other.read("optimizer", other_optimizer);
    torch::optim::AdamW optimizer(no_spn.model->parameters(), torch::optim::AdamWOptions(1e-3));
    optimizer.load(other_optimizer);
    SaveCheckpoint(p.string(), *full.model, full.model->Name(), &optimizer, {}, full.cfg.ToYaml(false));
  });

  // Hand-made archives: absurd shapes, wrong types.
  auto crafted = [&](const std::string& what, const std::function<void(ArchiveParts&)>& change,
                     const std::function<void()>& before = {}, const std::function<void()>& after = {}) {
    add(what, [&full, change, before, after](const fs::path& p) {
      ArchiveParts parts;
      change(parts);
      if (before) before();
      WriteArchive(full, parts, p);
      if (after) after();
    });
  };
  crafted("progress is a 100000 x 100000 tensor",
          [](ArchiveParts& a) { a.progress = torch::zeros({1}, torch::kFloat64).expand({100000, 100000}); });
  crafted("progress is a string", [](ArchiveParts& a) { a.progress_as_string = true; });
  crafted("progress is empty", [](ArchiveParts& a) { a.progress = torch::zeros({0}, torch::kFloat64); });
  crafted("the RNG state is a float tensor of 7 values", [](ArchiveParts& a) { a.rng_state = torch::ones({7}); });
  crafted("the RNG state is a 100000 x 100000 byte tensor",
          [](ArchiveParts& a) { a.rng_state = torch::zeros({1}, torch::kUInt8).expand({100000, 100000}); });
  crafted("format_version is a string", [](ArchiveParts& a) { a.format_version = c10::IValue(std::string("1")); });
  crafted("format_version 999", [](ArchiveParts& a) { a.format_version = c10::IValue(int64_t{999}); });
  crafted("model_name is a number", [](ArchiveParts& a) { a.model_name = c10::IValue(int64_t{5}); });
  crafted("model_name names no model", [](ArchiveParts& a) { a.model_name = c10::IValue(std::string("no_such_model")); });
  crafted("the config is not YAML", [](ArchiveParts& a) { a.config = c10::IValue(std::string("model: [rayfusion\n  name: {")); });
  crafted("the config has an unknown key", [](ArchiveParts& a) { a.config = c10::IValue(std::string("model:\n  nmae: rayfusion\n")); });
  crafted("the config is a number", [](ArchiveParts& a) { a.config = c10::IValue(int64_t{42}); });
  crafted("the weights are a tensor, not a module", [](ArchiveParts& a) { a.model_as_tensor = true; });
  {
    // A weight of absurd shape: 100000 x 100000 (stride 0 over one value, so the file stays small).
    torch::Tensor weight;
    for (auto& p : full.model->named_parameters())
      if (p.value().dim() == 4) {
        weight = p.value();
        break;
      }
    auto saved = std::make_shared<torch::Tensor>();
    crafted(
        "a convolution weight is 100000 x 100000", [](ArchiveParts&) {},
        [weight, saved] {
          torch::NoGradGuard no_grad;
          *saved = weight.detach().clone();
          weight.set_data(torch::zeros({1}).expand({100000, 100000}));
        },
        [weight, saved] {
          torch::NoGradGuard no_grad;
          weight.set_data(*saved);
        });
    crafted(
        "a weight holds NaN", [](ArchiveParts&) {},
        [weight, saved] {
          torch::NoGradGuard no_grad;
          *saved = weight.detach().clone();
          weight.view({-1})[5] = std::numeric_limits<float>::quiet_NaN();
        },
        [weight, saved] {
          torch::NoGradGuard no_grad;
          weight.copy_(*saved);
        });
  }

  // The pristine checkpoint loads (so the mutations are what fails).
  {
    Case none;
    none.name = "pristine";
    none.rel = rel;
    none.may_stay_valid = true;
    fs::create_directories(root / "checkpoints");
    fs::copy_file(full_file, root / rel, fs::copy_options::overwrite_existing);
    const Result r = RunInProcess(none, root, [&] { return LoadLikeTheCommands(root / rel); }, 60.0);
    ASSERT_EQ(r.outcome, Outcome::kValid) << r.detail;
  }

  Tally tally;
  std::vector<Outcome> outcomes;
  {
    ScopedMemoryBound bound(uint64_t{2} << 30);
    for (size_t i = 0; i < cases.size(); ++i) {
      fs::remove_all(root);
      fs::create_directories(root);
      const std::string not_made = testing::ErrorMessageOf([&] { cases[i].apply(root); });
      const Result r = not_made.empty() ? RunInProcess(cases[i], root, [&] { return loaders[i](root / rel); })
                                        : Result{Outcome::kFailure, "the case could not be made: " + not_made};
      tally.Add(cases[i], r);
      outcomes.push_back(r.outcome);
    }
  }
  // A sample of the errors by `rayfusion export` in a child process (it loads the checkpoint as eval and
  // infer do).
  Tally children;
  int sampled = 0;
  for (size_t i = 0; i < cases.size() && sampled < 3; i += 5) {
    if (outcomes[i] != Outcome::kError || !as_the_commands[i]) continue;
    fs::remove_all(root);
    fs::create_directories(root);
    cases[i].apply(root);
    children.Add(cases[i], RunChild(cases[i], root,
                                    {"export", "--checkpoint", (root / rel).string(), "--height", "32", "--width", "48",
                                     "--output", (root / "model.pt").string()}));
    ++sampled;
  }
  ReportTallies(tally, "checkpoint loader", children, "checkpoint `rayfusion export` (child processes)", "`rayfusion export`: ");
  EXPECT_GE(tally.cases(), 40);
}

}  // namespace
}  // namespace rayfusion::fuzz
