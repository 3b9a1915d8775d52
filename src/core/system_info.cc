#include "core/system_info.h"

#if defined(__SSE__)
#include <xmmintrin.h>
#endif

#include <omp.h>
#include <spdlog/spdlog.h>
#include <torch/torch.h>

#include <fstream>
#include <thread>

#include "core/config.h"
#include "core/cpu_allocator.h"
#include "core/option_binder.h"
#include "core/error.h"

#ifndef RAYFUSION_VERSION
#define RAYFUSION_VERSION "0.0.0"
#endif
#ifndef RAYFUSION_BUILD_TYPE
#define RAYFUSION_BUILD_TYPE "unknown"
#endif

namespace rayfusion {

namespace {

std::string MappedBlasLibrary() {
  // Force BLAS to load (LibTorch resolves it lazily on first matmul).
  (void)torch::mm(torch::ones({2, 2}), torch::ones({2, 2}));
  std::ifstream maps("/proc/self/maps");
  std::string line, found;
  while (std::getline(maps, line)) {
    const auto slash = line.find('/');
    if (slash == std::string::npos) continue;
    const std::string path = line.substr(slash);
    const std::string name = path.substr(path.rfind('/') + 1);
    if (name.find("openblas") != std::string::npos || name.rfind("libblas", 0) == 0 ||
        name.find("mkl_rt") != std::string::npos || name.find("blis") != std::string::npos) {
      found = path;
      if (name.find("libblas") == std::string::npos) break;  // the alternative's real target wins
    }
  }
  if (found.empty()) return "unknown (none mapped)";
  std::error_code ec;
  const auto real = std::filesystem::canonical(found, ec);
  return ec ? found : real.string();
}

double ReadStatusMiB(const char* field) {
  std::ifstream status("/proc/self/status");
  std::string line;
  const std::string prefix = std::string(field) + ":";
  while (std::getline(status, line)) {
    if (line.rfind(prefix, 0) == 0) return std::stod(line.substr(prefix.size())) / 1024.0;  // kB
  }
  return 0.0;
}

}  // namespace

SystemInfo GetSystemInfo() {
  SystemInfo info;
  info.project_version = RAYFUSION_VERSION;
  info.torch_version = StrCat(TORCH_VERSION_MAJOR, ".", TORCH_VERSION_MINOR, ".", TORCH_VERSION_PATCH);
  info.intra_op_threads = at::get_num_threads();
  info.hardware_cores = static_cast<int>(std::thread::hardware_concurrency());
  info.blas_library = MappedBlasLibrary();
  info.cuda_available = torch::cuda::is_available();
#ifdef RAYFUSION_WITH_DISTRIBUTED
  info.distributed_available = true;
#endif
  info.build_type = RAYFUSION_BUILD_TYPE;
  const bool avx512 = CpuHasFlag("avx512bw") && CpuHasFlag("avx512vl") && CpuHasFlag("avx512dq");
  info.bf16 = !avx512 ? "no" : (CpuHasFlag("avx512_bf16") || CpuHasFlag("amx_bf16")) ? "native" : "converted";
  return info;
}

bool CpuHasFlag(const std::string& flag) {
  // The "flags" line of the first processor, with a space on either side.
  static const std::string flags = [] {
    std::ifstream in("/proc/cpuinfo");
    std::string line;
    while (std::getline(in, line))
      if (line.rfind("flags", 0) == 0) {
        const size_t colon = line.find(':');
        return " " + (colon == std::string::npos ? std::string() : line.substr(colon + 1)) + " ";
      }
    return std::string();
  }();
  return flags.find(" " + flag + " ") != std::string::npos;
}

void SystemOptions::Bind(OptionBinder& b) {
  b.Int("system.threads", &threads, "intra-op CPU threads for LibTorch (at::set_num_threads); 0 = all cores", 0, 1024);
  b.Choice("system.device", &device, "device to run on; cuda needs a CUDA build of LibTorch", {"cpu", "cuda"});
  b.Int("system.seed", &seed, "seed for every random choice (sparse sampling, augmentation, init)", 0, 4294967295.0);
  b.Choice("system.cpu_allocator", &cpu_allocator,
           "LibTorch CPU allocator: caching keeps large blocks (>= 128 KiB; huge pages from 2 MiB) for reuse, so a step "
           "does not re-fault its memory every frame (src/core/cpu_allocator.h); default = c10's malloc-based one. "
           "Takes effect at the start of a process",
           {"caching", "default"});
  b.Int("system.cpu_allocator_slack_mib", &caching_allocator.slack_mib,
        "caching allocator: free blocks kept beyond the peak of live blocks, MiB", 0, 1048576);
  b.Choice("system.log_level", &log_level, "spdlog level", {"trace", "debug", "info", "warn", "error"});
  b.Bool("system.flush_denormals", &flush_denormals,
         "treat floats below 1.2e-38 as zero (x86 FTZ + DAZ on every compute thread): an op on such a "
         "denormal can cost a CPU many times an ordinary one; training ran faster with them flushed "
         "(docs/history/speed-log.md)");
}

namespace {
#if defined(__SSE__)
constexpr unsigned kFlushToZero = 0x8000, kDenormalsAreZero = 0x0040;  // MXCSR bits
void SetThisThreadFlushDenormals(bool on) {
  const unsigned csr = _mm_getcsr();
  _mm_setcsr(on ? (csr | kFlushToZero | kDenormalsAreZero) : (csr & ~(kFlushToZero | kDenormalsAreZero)));
}
#endif
}  // namespace

bool SetFlushDenormals(bool on) {
#if defined(__SSE__)
  // The OpenMP team that at::parallel_for uses, and this thread: threads it starts later (the loader's)
  // inherit its floating-point environment (POSIX pthread_create).
#pragma omp parallel
  SetThisThreadFlushDenormals(on);
  SetThisThreadFlushDenormals(on);
  return true;
#else
  return !on;
#endif
}

bool FlushDenormals() {
#if defined(__SSE__)
  return (_mm_getcsr() & (kFlushToZero | kDenormalsAreZero)) == (kFlushToZero | kDenormalsAreZero);
#else
  return false;
#endif
}

int UseSerialComputeOnThisThread() {
  // at::get_num_threads first: ATen sets a thread's team size from the process-wide setting the first time
  // the thread runs an op (lazy_init_num_threads), which would undo a team size set before it.
  const int before = at::get_num_threads();
  omp_set_num_threads(1);  // this thread's OpenMP setting only, unlike at::set_num_threads (process-wide)
  return before;
}

void ApplySystemConfig(const Config& cfg) {
  const SystemOptions o = ReadOptions<SystemOptions>(cfg);
  const int cores = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  at::set_num_threads(o.threads > 0 ? static_cast<int>(o.threads) : cores);
  SetFlushDenormals(o.flush_denormals);
  torch::manual_seed(o.seed);
  spdlog::set_level(spdlog::level::from_str(o.log_level));
  if (o.cpu_allocator == "caching") InstallCachingCpuAllocator(o.caching_allocator);
  if (o.device == "cuda") {
    RAYFUSION_CHECK(torch::cuda::is_available(),
                    "config key 'system.device' is cuda but this LibTorch build has no CUDA device; "
                    "use system.device=cpu or build against a CUDA LibTorch (see docs/install.md)");
  }
}

double PeakResidentMemoryMiB() { return ReadStatusMiB("VmHWM"); }
double ResidentMemoryMiB() { return ReadStatusMiB("VmRSS"); }

}  // namespace rayfusion
