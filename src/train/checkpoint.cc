#include "train/checkpoint.h"

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <set>
#include <vector>

#include "core/crc32.h"
#include "core/error.h"
#include "core/file_util.h"
#include "train/cpu_rng_state.h"

namespace rayfusion {

namespace fs = std::filesystem;

namespace {

constexpr int64_t kFormatVersion = 1;

torch::Tensor ProgressTensor(const TrainingProgress& p) {
  return torch::tensor({static_cast<double>(p.epoch), static_cast<double>(p.step),
                        static_cast<double>(p.batch_in_epoch), p.best_val_mae, p.lr, p.elapsed_s},
                       torch::kFloat64);
}

TrainingProgress ProgressFromTensor(const torch::Tensor& t, const std::string& path) {
  // 5 values before the elapsed time was recorded (2026-12-16): such a run resumes with its time count at 0.
  RAYFUSION_CHECK(t.numel() == 5 || t.numel() == 6, path, ": checkpoint progress record has ", t.numel(),
                  " values, expected 6");
  auto a = t.to(torch::kFloat64).contiguous();
  const double* v = a.data_ptr<double>();
  TrainingProgress p;
  p.epoch = static_cast<int64_t>(v[0]);
  p.step = static_cast<int64_t>(v[1]);
  p.batch_in_epoch = static_cast<int64_t>(v[2]);
  p.best_val_mae = v[3];
  p.lr = v[4];
  p.elapsed_s = t.numel() == 6 ? v[5] : 0.0;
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

// LibTorch reports a corrupt archive with whatever its layers throw (c10::Error, std::out_of_range from a
// pickled entry naming no record, ...): each becomes an error naming the file.
template <typename Fn>
auto NamingTheFile(const std::string& path, Fn&& fn) -> decltype(fn()) {
  try {
    return fn();
  } catch (const Error&) {
    throw;
  } catch (const c10::Error& e) {
    Fail(path, ": not a readable checkpoint (truncated, corrupt or another format): ",
         std::string(e.what_without_backtrace()).substr(0, 200));
  } catch (const std::exception& e) {
    Fail(path, ": not a readable checkpoint (truncated, corrupt or another format): ", std::string(e.what()).substr(0, 200));
  }
}

// ---- The zip's own checksums. A checkpoint is a zip of stored (uncompressed) records, each with the CRC-32
// of its bytes in the central directory; LibTorch's reader does not check them, so flipped bits in the
// weights would load as other weights. Zip64 fields (which LibTorch writes) are followed.

uint64_t Le(const std::string& b, size_t at, int bytes) {
  uint64_t v = 0;
  for (int i = bytes - 1; i >= 0; --i) v = (v << 8) | static_cast<uint8_t>(b.at(at + i));
  return v;
}

void VerifyZipChecksums(const std::string& path) {
  auto corrupt = [&](const std::string& why) {
    Fail(path, ": not a readable checkpoint (truncated, corrupt or another format): ", why);
  };
  std::ifstream in(path, std::ios::binary);
  in.seekg(0, std::ios::end);
  const std::streamoff end = in.tellg();
  if (!in || end < 22) corrupt("too short for a zip archive");
  auto read_at = [&](uint64_t offset, uint64_t size) {
    if (offset > static_cast<uint64_t>(end) || size > static_cast<uint64_t>(end) - offset)
      corrupt("a zip record points past the end of the file");
    std::string bytes(size, '\0');
    in.seekg(static_cast<std::streamoff>(offset));
    in.read(bytes.data(), static_cast<std::streamsize>(size));
    if (!in) corrupt("cannot read it");
    return bytes;
  };
  // The end-of-central-directory record: the last 22 bytes (LibTorch writes no archive comment).
  const uint64_t eocd = static_cast<uint64_t>(end) - 22;
  const std::string tail = read_at(eocd, 22);
  if (Le(tail, 0, 4) != 0x06054b50) corrupt("no zip directory at its end");
  uint64_t entries = Le(tail, 10, 2), cd_size = Le(tail, 12, 4), cd_offset = Le(tail, 16, 4);
  if (entries == 0xFFFF || cd_size == 0xFFFFFFFF || cd_offset == 0xFFFFFFFF) {
    if (eocd < 20) corrupt("no zip64 directory locator");
    const std::string locator = read_at(eocd - 20, 20);
    if (Le(locator, 0, 4) != 0x07064b50) corrupt("no zip64 directory locator");
    const std::string eocd64 = read_at(Le(locator, 8, 8), 56);
    if (Le(eocd64, 0, 4) != 0x06064b50) corrupt("no zip64 directory");
    entries = Le(eocd64, 32, 8);
    cd_size = Le(eocd64, 40, 8);
    cd_offset = Le(eocd64, 48, 8);
  }
  const std::string cd = read_at(cd_offset, cd_size);
  size_t at = 0;
  std::vector<char> chunk(1 << 16);
  for (uint64_t e = 0; e < entries; ++e) {
    if (at + 46 > cd.size() || Le(cd, at, 4) != 0x02014b50) corrupt("a damaged zip directory");
    const uint64_t method = Le(cd, at + 10, 2), crc = Le(cd, at + 16, 4);
    uint64_t size = Le(cd, at + 24, 4), local = Le(cd, at + 42, 4);
    const size_t name_len = Le(cd, at + 28, 2), extra_len = Le(cd, at + 30, 2), comment_len = Le(cd, at + 32, 2);
    if (at + 46 + name_len + extra_len + comment_len > cd.size()) corrupt("a damaged zip directory");
    const std::string name = cd.substr(at + 46, name_len);
    // Zip64: sizes and offset that do not fit 32 bits are in extra field 0x0001, in this order.
    for (size_t x = at + 46 + name_len; x + 4 <= at + 46 + name_len + extra_len;) {
      const uint64_t id = Le(cd, x, 2), len = Le(cd, x + 2, 2);
      if (id == 0x0001) {
        size_t field = x + 4;
        if (size == 0xFFFFFFFF && field + 8 <= x + 4 + len) size = Le(cd, field, 8), field += 8;
        if (Le(cd, at + 20, 4) == 0xFFFFFFFF && field + 8 <= x + 4 + len) field += 8;  // compressed size
        if (local == 0xFFFFFFFF && field + 8 <= x + 4 + len) local = Le(cd, field, 8);
      }
      x += 4 + len;
    }
    at += 46 + name_len + extra_len + comment_len;
    if (method != 0) continue;  // compressed: LibTorch never writes those; nothing to compare byte for byte
    const std::string header = read_at(local, 30);
    if (Le(header, 0, 4) != 0x04034b50) corrupt("the zip record of " + name + " is damaged");
    uint64_t offset = local + 30 + Le(header, 26, 2) + Le(header, 28, 2);
    if (offset > static_cast<uint64_t>(end) || size > static_cast<uint64_t>(end) - offset)
      corrupt("the zip record of " + name + " points past the end of the file");
    in.seekg(static_cast<std::streamoff>(offset));
    uint32_t computed = 0;
    for (uint64_t left = size; left > 0;) {
      const size_t n = static_cast<size_t>(std::min<uint64_t>(left, chunk.size()));
      in.read(chunk.data(), static_cast<std::streamsize>(n));
      if (!in) corrupt("cannot read the record " + name);
      computed = Crc32Update(computed, chunk.data(), n);
      left -= n;
    }
    if (computed != crc) corrupt(StrCat("the record ", name, " fails its CRC-32 check (its bytes changed after it was written)"));
  }
}

torch::serialize::InputArchive OpenArchive(const std::string& path) {
  RAYFUSION_CHECK(fs::exists(path), path, ": checkpoint does not exist");
  RAYFUSION_CHECK(fs::is_regular_file(path), path, ": checkpoint is not a file");
  VerifyZipChecksums(path);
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
  torch::serialize::InputArchive averaged;
  info.has_averaged_weights = archive.try_read("averaged", averaged);
  return info;
}

// Loads the weights archived under `key` ("model" or "averaged") into `model`, strictly.
void LoadWeights(torch::serialize::InputArchive& archive, const std::string& key, const CheckpointInfo& info,
                 const std::string& path, torch::nn::Module& model) {
  torch::serialize::InputArchive weights;
  RAYFUSION_CHECK(archive.try_read(key, weights), path, ": checkpoint has no ", key, " weights");
  std::vector<std::string> problems;
  LoadModuleStrict(model, weights, "", problems);
  if (!problems.empty()) {
    std::string list;
    for (size_t i = 0; i < problems.size() && i < 12; ++i) list += "\n  " + problems[i];
    if (problems.size() > 12) list += StrCat("\n  ... and ", problems.size() - 12, " more");
    Fail(path, ": checkpoint of model '", info.model_name, "' does not match this model (", problems.size(),
         " differences; was it trained with another model or config?):", list);
  }
  // SaveCheckpoint never writes non-finite weights: a file holding them is corrupt.
  for (const auto& p : model.named_parameters())
    RAYFUSION_CHECK(torch::isfinite(p.value()).all().item<bool>(), path, ": checkpoint holds NaN or infinite ",
                    key == "model" ? "" : "averaged ", "weights (", p.key(), "): the file is corrupt");
}

CheckpointInfo LoadCheckpointUnguarded(const std::string& path, torch::nn::Module& model,
                                       torch::optim::Optimizer* optimizer, bool restore_rng,
                                       CheckpointWeights weights) {
  auto archive = OpenArchive(path);
  CheckpointInfo info = ReadInfo(archive, path);
  info.loaded_averaged = weights == CheckpointWeights::kAveragedIfPresent && info.has_averaged_weights;
  LoadWeights(archive, info.loaded_averaged ? "averaged" : "model", info, path, model);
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
    if (archive.try_read("rng_state", rng)) SetCpuRngState(rng);
  }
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
                    const std::string& config_yaml, const torch::nn::Module* averaged) {
  RAYFUSION_CHECK(AllParametersFinite(model), "refusing to write ", path,
                  ": the model has NaN or infinite parameters (the previous checkpoint is kept)");
  RAYFUSION_CHECK(averaged == nullptr || AllParametersFinite(*averaged), "refusing to write ", path,
                  ": the averaged weights are NaN or infinite (the previous checkpoint is kept)");
  torch::serialize::OutputArchive archive;
  archive.write("format_version", c10::IValue(kFormatVersion));
  archive.write("model_name", c10::IValue(model_name));
  archive.write("config", c10::IValue(config_yaml));
  archive.write("progress", ProgressTensor(progress));
  torch::serialize::OutputArchive model_archive;
  model.save(model_archive);
  archive.write("model", model_archive);
  if (averaged) {
    torch::serialize::OutputArchive averaged_archive;
    averaged->save(averaged_archive);
    archive.write("averaged", averaged_archive);
  }
  if (optimizer) {
    torch::serialize::OutputArchive optim_archive;
    optimizer->save(optim_archive);
    archive.write("optimizer", optim_archive);
  }
  archive.write("rng_state", CpuRngState());
  // Through the one atomic writer: a failed write (disk full, read-only folder) is an error naming `path`
  // and the errno text, and the previous file at `path` stays as it was.
  // fsynced: a checkpoint is what a resume trusts, after a kill or a power loss alike.
  AtomicWriteFile(path, [&](std::ostream& out) { archive.save_to(out); }, Durability::kFsync);
}

CheckpointWeights ParseCheckpointWeights(const std::string& name) {
  if (name == "averaged") return CheckpointWeights::kAveragedIfPresent;
  if (name == "trained") return CheckpointWeights::kTrained;
  Fail("checkpoint weights '", name, "' unknown: averaged | trained");
}

CheckpointInfo LoadCheckpoint(const std::string& path, torch::nn::Module& model, torch::optim::Optimizer* optimizer,
                              bool restore_rng, CheckpointWeights weights) {
  return NamingTheFile(path, [&] { return LoadCheckpointUnguarded(path, model, optimizer, restore_rng, weights); });
}

bool LoadAveragedWeights(const std::string& path, torch::nn::Module& averaged) {
  return NamingTheFile(path, [&] {
    auto archive = OpenArchive(path);
    const CheckpointInfo info = ReadInfo(archive, path);
    if (!info.has_averaged_weights) return false;
    LoadWeights(archive, "averaged", info, path, averaged);
    return true;
  });
}

CheckpointInfo ReadCheckpointInfo(const std::string& path) {
  return NamingTheFile(path, [&] {
    auto archive = OpenArchive(path);
    return ReadInfo(archive, path);
  });
}

}  // namespace rayfusion
