// What the machine and build look like (LibTorch version, threads, BLAS), and applying the `system.*`
// config section (threads, seed, log level) at the start of every command.
#pragma once

#include <cstdint>
#include <string>

#include "core/cpu_allocator.h"

namespace rayfusion {

class Config;
class OptionBinder;

// system.* (core/option_binder.h): what ApplySystemConfig sets up, the device and the seed. The model layer
// binds system.cpu_training_kernels and system.precision (models/model_registry.h).
struct SystemOptions {
  int64_t threads = 0;                     // intra-op threads; 0 = all cores
  std::string device = "cpu";              // cpu | cuda
  uint64_t seed = 0;                       // every random choice derives from it
  std::string cpu_allocator = "caching";   // caching | default
  CachingCpuAllocatorOptions caching_allocator;  // system.cpu_allocator_slack_mib
  std::string log_level = "info";
  bool flush_denormals = true;             // FTZ + DAZ on the compute threads (SetFlushDenormals)
  void Bind(OptionBinder& b);
};

// Denormal floats (magnitude below 1.2e-38) read and written as zero on this thread and on every thread
// of the OpenMP team LibTorch computes with (x86 MXCSR FTZ and DAZ): an op on a denormal can cost an x86
// core many times an ordinary one (microcode assists), and `rayfusion train` ran 5-25 % faster with them
// flushed in 6 of 8 alternating rounds, as fast in the other 2 (docs/history/speed-log.md). Set by
// ApplySystemConfig from system.flush_denormals (default on). Returns false where the CPU has no such
// mode (non-x86) and `on` was asked.
bool SetFlushDenormals(bool on);
// Whether this thread flushes denormals.
bool FlushDenormals();

// LibTorch ops called on this thread run on it alone. For background threads (the data loader's): OpenMP
// gives every thread that starts a parallel region its own team of system.threads threads, and after each
// op those teams spin-wait on the cores the training step's team computes on. With the loader's 2 workers
// on 2 cores, `rayfusion train` at 176x256 took ~1010 ms per step against ~890 with them running serially,
// for ~5 ms of loading work per step (docs/history/speed-log.md). Returns the team size this thread had.
int UseSerialComputeOnThisThread();

struct SystemInfo {
  std::string project_version;
  std::string torch_version;
  int intra_op_threads = 0;
  int hardware_cores = 0;
  std::string blas_library;  // the BLAS shared object mapped into this process
  bool cuda_available = false;
  bool distributed_available = false;  // built with Gloo distributed training
  std::string build_type;
  // bf16 convolutions (system.precision=bf16): "native" (AVX-512 BF16 or AMX-BF16: the fast case),
  // "converted" (AVX-512 without BF16: runs, little faster than fp32) or "no" (refused).
  std::string bf16;
};

SystemInfo GetSystemInfo();

// True when /proc/cpuinfo lists `flag` (e.g. "avx512_bf16") for the first processor.
bool CpuHasFlag(const std::string& flag);

// Sets at::set_num_threads (0 = all cores), the global seed, spdlog's level and the CPU allocator from `cfg`
// (SystemOptions).
void ApplySystemConfig(const Config& cfg);

// Peak resident memory of this process so far (VmHWM), in MiB; 0 where /proc is unavailable.
double PeakResidentMemoryMiB();
// Current resident memory (VmRSS), in MiB.
double ResidentMemoryMiB();

}  // namespace rayfusion
