#include "core/system_info.h"

#include <ATen/Parallel.h>
#include <gtest/gtest.h>

#include <atomic>

namespace rayfusion {
namespace {

// With system.flush_denormals a denormal operand reads as zero on this thread and on LibTorch's compute
// threads; turned off, it is a number again.
TEST(FlushDenormals, DenormalsReadAsZeroOnEveryComputeThreadUntilTurnedOff) {
  if (!SetFlushDenormals(true)) GTEST_SKIP() << "this CPU has no flush-to-zero mode";
  volatile float tiny = 1e-39f;  // below FLT_MIN: a denormal
  EXPECT_TRUE(FlushDenormals());
  EXPECT_EQ(tiny * 1.0f, 0.0f);
  std::atomic<int> flushing{0}, chunks{0};
  at::parallel_for(0, 64, 1, [&](int64_t begin, int64_t end) {
    for (int64_t i = begin; i < end; ++i) {
      ++chunks;
      if (FlushDenormals() && tiny * 1.0f == 0.0f) ++flushing;
    }
  });
  EXPECT_EQ(flushing.load(), chunks.load());
  EXPECT_TRUE(SetFlushDenormals(false));
  EXPECT_FALSE(FlushDenormals());
  EXPECT_GT(tiny * 1.0f, 0.0f);
  at::parallel_for(0, 64, 1, [&](int64_t begin, int64_t end) {
    for (int64_t i = begin; i < end; ++i) EXPECT_GT(tiny * 1.0f, 0.0f);
  });
}

}  // namespace
}  // namespace rayfusion
