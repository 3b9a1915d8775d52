// Per-operator time and floating-point work of the LibTorch ops run on the calling thread, from
// RecordFunction callbacks (the hooks PyTorch's profiler uses). The model benchmark uses it for the share
// of time per op and for the achieved GFLOP/s of a step. FLOPs (a multiply-add = 2) are counted for the
// ops that do the arithmetic: aten::convolution (any dimension), aten::addmm, aten::mm, aten::bmm,
// aten::baddbmm and our ray attention kernel (rayfusion::ray_attention_core); element-wise ops are not
// counted, so the rate compares with sgemm's.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "core/non_copyable.h"

namespace rayfusion {

// One call of an op: its own time and the sizes of its tensor inputs (non-tensor inputs empty).
struct OpCall {
  std::string name;
  // The ops it ran inside, outermost first ("" at the top level), e.g. "aten::contiguous > aten::clone" for
  // aten::copy_, or the autograd node in backward ("ConvolutionBackward0 > aten::convolution_backward").
  std::string caller;
  std::vector<std::vector<int64_t>> input_sizes;
  double self_ms = 0.0;
};

struct OpStats {
  int64_t calls = 0;
  double self_ms = 0.0;  // time in the op itself, without the ops it called
  double flops = 0.0;
};

class OpProfile : NonCopyable {
 public:
  // Starts recording the ops of the calling thread; one OpProfile per thread at a time.
  OpProfile();
  ~OpProfile();

  // Stops recording (idempotent); the statistics stay readable.
  void Stop();
  const std::map<std::string, OpStats>& ops() const { return ops_; }
  double TotalFlops() const;
  double TotalSelfMs() const;
  // The `n` calls with the largest self time, slowest first: where the time of an op name goes.
  std::vector<OpCall> SlowestCalls(size_t n) const;

 private:
  friend struct OpProfileCallbacks;
  uint64_t handle_ = 0;
  bool running_ = false;
  std::map<std::string, OpStats> ops_;
  std::vector<OpCall> calls_;
};

// FLOPs of one call of the op `name` from the sizes of its tensor inputs (in order; non-tensor inputs
// empty) and of its first output; 0 for ops that are not counted.
double CountedFlops(const std::string& name, const std::vector<std::vector<int64_t>>& input_sizes,
                    const std::vector<int64_t>& output_sizes);

}  // namespace rayfusion
