#include "core/cpu_allocator.h"

#include <c10/core/CPUAllocator.h>
#include <c10/core/impl/alloc_cpu.h>
#include <sys/mman.h>

#include <algorithm>
#include <atomic>
#include <map>
#include <mutex>
#include <new>
#include <unordered_map>

namespace rayfusion {

namespace {

constexpr size_t kHugePage = size_t{2} << 20;
constexpr size_t kSmallGranule = size_t{64} << 10;

size_t RoundUp(size_t n, size_t granule) { return (n + granule - 1) / granule * granule; }

class CachingCpuAllocator final : public c10::Allocator {
 public:
  c10::DataPtr allocate(size_t nbytes) const override {
    if (nbytes < static_cast<size_t>(options_.min_block_bytes)) {
      void* p = c10::alloc_cpu(nbytes);
      return {p, p, &Delete, c10::Device(c10::DeviceType::CPU)};
    }
    void* p = const_cast<CachingCpuAllocator*>(this)->AllocateLarge(nbytes);
    return {p, p, &Delete, c10::Device(c10::DeviceType::CPU)};
  }
  c10::DeleterFnPtr raw_deleter() const override { return &Delete; }

  void SetOptions(const CachingCpuAllocatorOptions& options) {
    std::lock_guard<std::mutex> lock(mutex_);
    options_ = options;
  }
  CachingCpuAllocatorStats Stats() {
    std::lock_guard<std::mutex> lock(mutex_);
    return stats_;
  }
  void ReleaseCached() {
    std::lock_guard<std::mutex> lock(mutex_);
    for (const auto& [size, p] : free_) munmap(p, size);
    free_.clear();
    stats_.cached_bytes = 0;
  }

  static CachingCpuAllocator& Instance() {
    // Leaked on purpose: tensors may die after static destructors ran.
    static auto* instance = new CachingCpuAllocator();
    return *instance;
  }

 private:
  static void Delete(void* p) { Instance().Free(p); }

  void* AllocateLarge(size_t nbytes) {
    const size_t size = nbytes >= kHugePage ? RoundUp(nbytes, kHugePage) : RoundUp(nbytes, kSmallGranule);
    std::lock_guard<std::mutex> lock(mutex_);
    // Best fit, wasting at most 1/8 of the block, so one big block is not pinned by a small request.
    auto it = free_.lower_bound(size);
    if (it != free_.end() && it->first - size <= it->first / 8) {
      void* p = it->second;
      const size_t block = it->first;
      free_.erase(it);
      stats_.cached_bytes -= static_cast<int64_t>(block);
      live_[p] = block;
      AddLive(block);
      ++stats_.hits;
      return p;
    }
    // Keep mapped memory (live + cached + this block) within the live high-water mark plus the slack.
    const int64_t budget = std::max(stats_.peak_live_bytes, stats_.live_bytes + static_cast<int64_t>(size)) +
                           options_.slack_mib * (int64_t{1} << 20);
    while (!free_.empty() && stats_.live_bytes + stats_.cached_bytes + static_cast<int64_t>(size) > budget) {
      auto victim = std::prev(free_.end());  // the largest cached block
      munmap(victim->second, victim->first);
      stats_.cached_bytes -= static_cast<int64_t>(victim->first);
      free_.erase(victim);
    }
    void* p = Map(size);
    if (p == nullptr && !free_.empty()) {  // out of address space or memory: drop the cache and retry
      for (const auto& [s, q] : free_) munmap(q, s);
      free_.clear();
      stats_.cached_bytes = 0;
      p = Map(size);
    }
    if (p == nullptr) throw std::bad_alloc();
    live_[p] = size;
    AddLive(size);
    ++stats_.misses;
    return p;
  }

  static void* Map(size_t size) {
    if (size < kHugePage) {
      void* p = mmap(nullptr, size, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
      return p == MAP_FAILED ? nullptr : p;
    }
    // Over-map by one huge page and trim, so the block starts on a 2 MiB boundary and can be backed by
    // transparent huge pages (512x fewer faults).
    const size_t span = size + kHugePage;
    void* raw = mmap(nullptr, span, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
    if (raw == MAP_FAILED) return nullptr;
    const auto base = reinterpret_cast<uintptr_t>(raw);
    const uintptr_t aligned = RoundUp(base, kHugePage);
    if (aligned > base) munmap(raw, aligned - base);
    const uintptr_t end = base + span, block_end = aligned + size;
    if (end > block_end) munmap(reinterpret_cast<void*>(block_end), end - block_end);
    void* p = reinterpret_cast<void*>(aligned);
    madvise(p, size, MADV_HUGEPAGE);  // advisory: ignored where THP is off
    return p;
  }

  void AddLive(size_t size) {
    stats_.live_bytes += static_cast<int64_t>(size);
    stats_.peak_live_bytes = std::max(stats_.peak_live_bytes, stats_.live_bytes);
  }

  void Free(void* p) {
    if (p == nullptr) return;
    std::unique_lock<std::mutex> lock(mutex_);
    auto it = live_.find(p);
    if (it == live_.end()) {
      lock.unlock();
      c10::free_cpu(p);
      return;
    }
    const size_t size = it->second;
    live_.erase(it);
    stats_.live_bytes -= static_cast<int64_t>(size);
    free_.emplace(size, p);
    stats_.cached_bytes += static_cast<int64_t>(size);
  }

  std::mutex mutex_;
  CachingCpuAllocatorOptions options_;
  CachingCpuAllocatorStats stats_;
  std::unordered_map<void*, size_t> live_;
  std::multimap<size_t, void*> free_;
};

std::atomic<bool> g_installed{false};

}  // namespace

void InstallCachingCpuAllocator(const CachingCpuAllocatorOptions& options) {
  auto& allocator = CachingCpuAllocator::Instance();
  allocator.SetOptions(options);
  if (!g_installed.exchange(true)) c10::SetCPUAllocator(&allocator, /*priority=*/1);
}

bool CachingCpuAllocatorInstalled() { return g_installed.load(); }

CachingCpuAllocatorStats GetCachingCpuAllocatorStats() { return CachingCpuAllocator::Instance().Stats(); }

void ReleaseCachedCpuMemory() { CachingCpuAllocator::Instance().ReleaseCached(); }

}  // namespace rayfusion
