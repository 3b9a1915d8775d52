// A caching CPU allocator for LibTorch. Why: on this kind of machine a page fault costs ~10-20 us, and
// glibc hands every tensor above its mmap threshold back to the kernel when it dies, so each frame of a
// 384x512 step re-faults gigabytes (measured: 14 s of system time in an 8.9 s frame). This allocator keeps
// large blocks (mapped with transparent huge pages) on a free list and reuses them, so after the first
// frame a step touches no new pages. Small blocks go to c10's default allocator. "Large" starts at
// glibc's default mmap threshold, 128 KiB: with it at 1 MiB, the 384x512 single-channel maps (768 KiB)
// came from glibc fresh each time, and a division over one took 1.4 ms instead of 0.04 (a bf16 frame's
// elementwise ops 401 -> 356 ms of self time summed over all ops, docs/history/speed-log.md).
#pragma once

#include <cstdint>

namespace rayfusion {

struct CachingCpuAllocatorOptions {
  int64_t min_block_bytes = 128 << 10;  // smaller requests go to c10's default allocator
  int64_t slack_mib = 32;              // cached (free) blocks kept beyond the peak of live blocks, MiB
};

struct CachingCpuAllocatorStats {
  int64_t live_bytes = 0;       // large blocks held by tensors now
  int64_t cached_bytes = 0;     // large blocks on the free list
  int64_t peak_live_bytes = 0;  // high-water mark of live_bytes
  int64_t hits = 0;             // large requests served from the free list
  int64_t misses = 0;           // large requests that mapped new memory
};

// Makes the caching allocator LibTorch's CPU allocator (tensors allocated before keep their own deleter).
// Idempotent; later calls only update the options.
void InstallCachingCpuAllocator(const CachingCpuAllocatorOptions& options = {});
bool CachingCpuAllocatorInstalled();
CachingCpuAllocatorStats GetCachingCpuAllocatorStats();
// Returns every cached block to the kernel.
void ReleaseCachedCpuMemory();

}  // namespace rayfusion
