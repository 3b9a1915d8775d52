#include "train/checkpoint.h"

#include <ATen/CPUGeneratorImpl.h>

#include <filesystem>
#include <mutex>
#include <set>

#include "core/error.h"
#include "core/file_util.h"

namespace rayfusion {

namespace fs = std::filesystem;

namespace {

constexpr int64_t kFormatVersion = 1;

torch::Tensor ProgressTensor(const TrainingProgress& p) {
  return torch::tensor({static_cast<double>(p.epoch), static_cast<double>(p.step),
                        static_cast<double>(p.batch_in_epoch), p.best_val_mae, p.lr},
                       torch::kFloat64);
}

TrainingProgress ProgressFromTensor(const torch::Tensor& t, const std::string& path) {
  RAYFUSION_CHECK(t.numel() == 5, path, ": checkpoint progress record has ", t.numel(), " values, expected 5");
  auto a = t.to(torch::kFloat64).contiguous();
  const double* v = a.data_ptr<double>();
  TrainingProgress p;
  p.epoch = static_cast<int64_t>(v[0]);
  p.step = static_cast<int64_t>(v[1]);
  p.batch_in_epoch = static_cast<int64_t>(v[2]);
  p.best_val_mae = v[3];
  p.lr = v[4];
  return p;
}

void LoadModuleStrict(torch::nn::Module& module, torch::serialize::InputArchive& archive, const std::string& prefix,
                      std::vector<std::string>& problems) {
  torch::NoGradGuard no_grad;
  std::set<std::string> expected;
  auto load_tensor = [&](const std::string& name, torch::Tensor& target, bool is_buffer) {
    expected.insert(name);
    torch::Tensor stored;
    if (!archive.try_read(name, stored, is_buffer)) {
      problems.push_back("missing " + prefix + name + " " + StrCat(target.sizes()));
      return;
    }
    if (stored.sizes() != target.sizes()) {
      problems.push_back("shape of " + prefix + name + ": checkpoint " + StrCat(stored.sizes()) + ", model " +
                         StrCat(target.sizes()));
      return;
    }
    target.copy_(stored);
  };
  for (auto& p : module.named_parameters(/*recurse=*/false)) load_tensor(p.key(), p.value(), false);
  for (auto& b : module.named_buffers(/*recurse=*/false)) load_tensor(b.key(), b.value(), true);
  for (const auto& child : module.named_children()) {
    expected.insert(child.key());
    torch::serialize::InputArchive sub;
    if (!archive.try_read(child.key(), sub)) {
      problems.push_back("missing module " + prefix + child.key());
      continue;
    }
    LoadModuleStrict(*child.value(), sub, prefix + child.key() + ".", problems);
  }
  for (const auto& key : archive.keys()) {
    if (!expected.count(key) && key != "training") problems.push_back("unexpected " + prefix + key);
  }
}

torch::serialize::InputArchive OpenArchive(const std::string& path) {
  RAYFUSION_CHECK(fs::exists(path), path, ": checkpoint does not exist");
  torch::serialize::InputArchive archive;
  try {
    archive.load_from(path);
  } catch (const c10::Error& e) {
    Fail(path, ": not a readable checkpoint (truncated or another format): ",
         std::string(e.what_without_backtrace()).substr(0, 200));
  }
  return archive;
}

CheckpointInfo ReadInfo(torch::serialize::InputArchive& archive, const std::string& path) {
  c10::IValue version, name, config;
  torch::Tensor progress;
  RAYFUSION_CHECK(archive.try_read("format_version", version) && version.isInt(), path,
                  ": not a RayFusion checkpoint (no format_version)");
  RAYFUSION_CHECK(version.toInt() == kFormatVersion, path, ": checkpoint format ", version.toInt(),
                  " is not supported (this build reads format ", kFormatVersion, ")");
  RAYFUSION_CHECK(archive.try_read("model_name", name) && name.isString(), path, ": checkpoint has no model name");
  RAYFUSION_CHECK(archive.try_read("config", config) && config.isString(), path, ": checkpoint has no config");
  RAYFUSION_CHECK(archive.try_read("progress", progress), path, ": checkpoint has no progress record");
  CheckpointInfo info;
  info.model_name = name.toStringRef();
  info.config_yaml = config.toStringRef();
  info.progress = ProgressFromTensor(progress, path);
  return info;
}

}  // namespace

bool AllParametersFinite(const torch::nn::Module& model) {
  for (const auto& p : model.parameters()) {
    if (!torch::isfinite(p).all().item<bool>()) return false;
  }
  return true;
}

void SaveCheckpoint(const std::string& path, const torch::nn::Module& model, const std::string& model_name,
                    torch::optim::Optimizer* optimizer, const TrainingProgress& progress,
                    const std::string& config_yaml) {
  RAYFUSION_CHECK(AllParametersFinite(model), "refusing to write ", path,
                  ": the model has NaN or infinite parameters (the previous checkpoint is kept)");
  torch::serialize::OutputArchive archive;
  archive.write("format_version", c10::IValue(kFormatVersion));
  archive.write("model_name", c10::IValue(model_name));
  archive.write("config", c10::IValue(config_yaml));
  archive.write("progress", ProgressTensor(progress));
  torch::serialize::OutputArchive model_archive;
  model.save(model_archive);
  archive.write("model", model_archive);
  if (optimizer) {
    torch::serialize::OutputArchive optim_archive;
    optimizer->save(optim_archive);
    archive.write("optimizer", optim_archive);
  }
  {
    auto gen = at::detail::getDefaultCPUGenerator();
    std::lock_guard<std::mutex> lock(gen.mutex());
    archive.write("rng_state", gen.get_state());
  }
  // Through the one atomic writer: a failed write (disk full, read-only folder) is an error naming `path`
  // and the errno text, and the previous file at `path` stays as it was.
  AtomicWriteFile(path, [&](std::ostream& out) { archive.save_to(out); });
}

CheckpointInfo LoadCheckpoint(const std::string& path, torch::nn::Module& model, torch::optim::Optimizer* optimizer,
                              bool restore_rng) {
  auto archive = OpenArchive(path);
  CheckpointInfo info = ReadInfo(archive, path);
  torch::serialize::InputArchive model_archive;
  RAYFUSION_CHECK(archive.try_read("model", model_archive), path, ": checkpoint has no model weights");
  std::vector<std::string> problems;
  LoadModuleStrict(model, model_archive, "", problems);
  if (!problems.empty()) {
    std::string list;
    for (size_t i = 0; i < problems.size() && i < 12; ++i) list += "\n  " + problems[i];
    if (problems.size() > 12) list += StrCat("\n  ... and ", problems.size() - 12, " more");
    Fail(path, ": checkpoint of model '", info.model_name, "' does not match this model (", problems.size(),
         " differences; was it trained with another model or config?):", list);
  }
  if (optimizer) {
    torch::serialize::InputArchive optim_archive;
    RAYFUSION_CHECK(archive.try_read("optimizer", optim_archive), path,
                    ": checkpoint has no optimiser state (weights-only); cannot resume training from it");
    try {
      optimizer->load(optim_archive);
    } catch (const c10::Error& e) {
      Fail(path, ": optimiser state does not match: ", std::string(e.what_without_backtrace()).substr(0, 200));
    }
  }
  if (restore_rng) {
    torch::Tensor rng;
    if (archive.try_read("rng_state", rng)) {
      auto gen = at::detail::getDefaultCPUGenerator();
      std::lock_guard<std::mutex> lock(gen.mutex());
      gen.set_state(rng);
    }
  }
  return info;
}

CheckpointInfo ReadCheckpointInfo(const std::string& path) {
  auto archive = OpenArchive(path);
  return ReadInfo(archive, path);
}

}  // namespace rayfusion
