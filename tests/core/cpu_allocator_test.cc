#include "core/cpu_allocator.h"

#include <gtest/gtest.h>
#include <c10/core/CPUAllocator.h>
#include <torch/torch.h>

namespace rayfusion {
namespace {

TEST(CachingCpuAllocatorTest, ReusesLargeBlocksAndKeepsDataIntact) {
  InstallCachingCpuAllocator();
  ASSERT_TRUE(CachingCpuAllocatorInstalled());
  const void* first_data = nullptr;
  {
    torch::Tensor a = torch::full({4, 1024, 1024}, 3.0f);  // 16 MiB: a large block
    first_data = a.data_ptr();
    EXPECT_FLOAT_EQ(a.sum().item<float>(), 3.0f * 4 * 1024 * 1024);
  }
  const CachingCpuAllocatorStats freed = GetCachingCpuAllocatorStats();
  EXPECT_GE(freed.cached_bytes, 16 << 20);
  torch::Tensor b = torch::empty({4, 1024, 1024});
  EXPECT_EQ(b.data_ptr(), first_data) << "a block of the same size must come from the free list";
  const CachingCpuAllocatorStats after = GetCachingCpuAllocatorStats();
  EXPECT_EQ(after.hits, freed.hits + 1);
  b.fill_(2.0f);
  EXPECT_FLOAT_EQ(b.mean().item<float>(), 2.0f);
  // Huge-page blocks start on a 2 MiB boundary.
  EXPECT_EQ(reinterpret_cast<uintptr_t>(b.data_ptr()) % (2u << 20), 0u);
}

TEST(CachingCpuAllocatorTest, SmallTensorsAndRawInterfaceWork) {
  InstallCachingCpuAllocator();
  torch::Tensor s = torch::arange(10, torch::kFloat32);
  EXPECT_FLOAT_EQ(s.sum().item<float>(), 45.0f);
  c10::Allocator* allocator = c10::GetCPUAllocator();
  ASSERT_NE(allocator->raw_deleter(), nullptr);
  void* small = allocator->raw_allocate(128);
  void* large = allocator->raw_allocate(3 << 20);
  static_cast<char*>(large)[(3 << 20) - 1] = 1;
  allocator->raw_deallocate(small);
  allocator->raw_deallocate(large);
}

TEST(CachingCpuAllocatorTest, DoesNotPinABigBlockForASmallRequest) {
  InstallCachingCpuAllocator();
  void* big_data = nullptr;
  {
    torch::Tensor big = torch::empty({64, 1024, 1024});  // 256 MiB
    big_data = big.data_ptr();
  }
  torch::Tensor small = torch::empty({1, 1024, 1024});  // 4 MiB must not take the 256 MiB block
  EXPECT_NE(small.data_ptr(), big_data);
  ReleaseCachedCpuMemory();
  EXPECT_EQ(GetCachingCpuAllocatorStats().cached_bytes, 0);
}

// A full-resolution single-channel map (384 x 512 floats, 768 KiB) is a cached block too: glibc would map
// and fault it afresh on every allocation.
TEST(CachingCpuAllocatorTest, AFullResolutionMapIsReusedFromTheCache) {
  InstallCachingCpuAllocator();
  const void* first = nullptr;
  { first = torch::ones({1, 1, 384, 512}).data_ptr(); }
  const CachingCpuAllocatorStats freed = GetCachingCpuAllocatorStats();
  torch::Tensor again = torch::empty({1, 1, 384, 512});
  EXPECT_EQ(again.data_ptr(), first);
  EXPECT_EQ(GetCachingCpuAllocatorStats().hits, freed.hits + 1);
  // Below 128 KiB: c10's default allocator, not counted.
  torch::Tensor small = torch::empty({1, 1, 100, 100});
  EXPECT_EQ(GetCachingCpuAllocatorStats().hits + GetCachingCpuAllocatorStats().misses, freed.hits + 1 + freed.misses);
}

}  // namespace
}  // namespace rayfusion
