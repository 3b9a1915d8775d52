#include "core/system_info.h"

#include <ATen/Parallel.h>
#include <gtest/gtest.h>

#include <torch/torch.h>

#include <atomic>
#include <mutex>
#include <set>
#include <thread>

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

// Ids of the threads an at::parallel_for started on the calling thread runs its chunks on.
std::set<int> ParallelForThreadIds() {
  std::mutex mutex;
  std::set<int> ids;
  at::parallel_for(0, 1 << 12, 1, [&](int64_t, int64_t) {
    volatile double sink = 0;
    for (int i = 0; i < 20000; ++i) sink = sink + i;  // long enough that both threads take chunks
    std::lock_guard<std::mutex> lock(mutex);
    ids.insert(at::get_thread_num());
  });
  return ids;
}

// A loader thread computes on itself alone (no team of its own spinning on the step's cores), also after
// its first op (ATen's lazy per-thread setup), and without changing the process-wide setting; a thread that
// does not ask gets the process-wide team.
TEST(UseSerialComputeOnThisThread, BackgroundThreadComputesAloneCallerKeepsItsTeam) {
  const int saved = at::get_num_threads();
  at::set_num_threads(2);
  int before = 0, after = 0, after_op = 0;
  std::set<int> serial_ids, default_ids;
  std::thread serial([&] {
    before = UseSerialComputeOnThisThread();
    after = at::get_num_threads();
    EXPECT_EQ(torch::arange(100000).sum().item<int64_t>(), int64_t{100000} * 99999 / 2);
    serial_ids = ParallelForThreadIds();
    after_op = at::get_num_threads();
  });
  serial.join();
  std::thread plain([&] { default_ids = ParallelForThreadIds(); });
  plain.join();
  EXPECT_EQ(before, 2);
  EXPECT_EQ(after, 1);
  EXPECT_EQ(after_op, 1);
  EXPECT_EQ(serial_ids, std::set<int>{0});
  EXPECT_EQ(default_ids.size(), 2u);  // the control: the same loop does use a team
  EXPECT_EQ(at::get_num_threads(), 2);
  at::set_num_threads(saved);
}

}  // namespace
}  // namespace rayfusion
