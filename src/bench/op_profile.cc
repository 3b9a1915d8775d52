#include "bench/op_profile.h"

#include <ATen/record_function.h>

#include <algorithm>
#include <chrono>

#include "core/error.h"

namespace rayfusion {

namespace {

double Product(const std::vector<int64_t>& v, size_t from = 0) {
  double p = 1.0;
  for (size_t i = from; i < v.size(); ++i) p *= static_cast<double>(v[i]);
  return p;
}

double NowMs() {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

struct CallContext : at::ObserverContext {
  std::string name;
  std::vector<std::vector<int64_t>> input_sizes;
  double start_ms = 0.0;
  double child_ms = 0.0;
  CallContext* parent = nullptr;
};

thread_local OpProfile* t_profile = nullptr;
thread_local CallContext* t_open = nullptr;  // innermost open call

bool Counted(const std::string& name) {
  return name == "aten::convolution" || name == "aten::addmm" || name == "aten::mm" || name == "aten::bmm" ||
         name == "aten::baddbmm" || name == "rayfusion::ray_attention_core" || name == "rayfusion::conv2d_activation";
}

}  // namespace

double CountedFlops(const std::string& name, const std::vector<std::vector<int64_t>>& in,
                    const std::vector<int64_t>& out) {
  auto size = [&](size_t i, size_t d) -> double {
    return i < in.size() && d < in[i].size() ? static_cast<double>(in[i][d]) : 0.0;
  };
  if (name == "aten::convolution") {
    // weight: C_out x C_in/groups x k...; every output element is a C_in/groups x k... dot product.
    return in.size() > 1 && in[1].size() >= 3 ? 2.0 * Product(out) * Product(in[1], 1) : 0.0;
  }
  if (name == "rayfusion::conv2d_activation") {
    // inputs x, weight, output (fused_conv.h): as a convolution.
    return in.size() > 2 && in[1].size() >= 3 ? 2.0 * Product(in[2]) * Product(in[1], 1) : 0.0;
  }
  if (name == "aten::mm") return 2.0 * size(0, 0) * size(0, 1) * size(1, 1);
  if (name == "aten::addmm") return 2.0 * size(1, 0) * size(1, 1) * size(2, 1);
  if (name == "aten::bmm") return 2.0 * size(0, 0) * size(0, 1) * size(0, 2) * size(1, 2);
  if (name == "aten::baddbmm") return 2.0 * size(1, 0) * size(1, 1) * size(1, 2) * size(2, 2);
  if (name == "rayfusion::ray_attention_core") {
    // q B x Dq x P x C, k B x Dk x P x C: q k^T and a v, each B P Dq Dk C multiply-adds.
    return 4.0 * size(0, 0) * size(0, 1) * size(0, 2) * size(1, 1) * size(0, 3);
  }
  return 0.0;
}

struct OpProfileCallbacks {
  static std::unique_ptr<at::ObserverContext> Start(const at::RecordFunction& fn) {
    if (t_profile == nullptr) return nullptr;
    auto ctx = std::make_unique<CallContext>();
    ctx->name = fn.name();
    for (const c10::IValue& v : fn.inputs()) {
      ctx->input_sizes.push_back(v.isTensor() ? v.toTensor().sizes().vec() : std::vector<int64_t>{});
    }
    ctx->parent = t_open;
    t_open = ctx.get();
    ctx->start_ms = NowMs();
    return ctx;
  }

  static void End(const at::RecordFunction& fn, at::ObserverContext* base) {
    auto* ctx = static_cast<CallContext*>(base);
    if (ctx == nullptr) return;
    const double elapsed = NowMs() - ctx->start_ms;
    t_open = ctx->parent;
    if (ctx->parent) ctx->parent->child_ms += elapsed;
    if (t_profile == nullptr) return;
    OpStats& s = t_profile->ops_[ctx->name];
    ++s.calls;
    s.self_ms += elapsed - ctx->child_ms;
    std::string callers;  // outermost first: "aten::contiguous > aten::clone"
    for (const CallContext* c = ctx->parent; c != nullptr; c = c->parent)
      callers = callers.empty() ? c->name : c->name + " > " + callers;
    t_profile->calls_.push_back({ctx->name, std::move(callers), ctx->input_sizes, elapsed - ctx->child_ms});
    if (Counted(ctx->name)) {
      std::vector<int64_t> out;
      const auto& outputs = fn.outputs();
      if (!outputs.empty() && outputs[0].isTensor()) out = outputs[0].toTensor().sizes().vec();
      s.flops += CountedFlops(ctx->name, ctx->input_sizes, out);
    }
  }
};

OpProfile::OpProfile() {
  RAYFUSION_CHECK(t_profile == nullptr, "OpProfile: this thread already records into another OpProfile");
  t_profile = this;
  t_open = nullptr;
  handle_ = at::addThreadLocalCallback(at::RecordFunctionCallback(&OpProfileCallbacks::Start, &OpProfileCallbacks::End)
                                           .needsInputs(true)
                                           .needsOutputs(true));
  running_ = true;
}

OpProfile::~OpProfile() { Stop(); }

void OpProfile::Stop() {
  if (!running_) return;
  at::removeCallback(handle_);
  t_profile = nullptr;
  t_open = nullptr;
  running_ = false;
}

double OpProfile::TotalFlops() const {
  double total = 0.0;
  for (const auto& [name, s] : ops_) total += s.flops;
  return total;
}

double OpProfile::TotalSelfMs() const {
  double total = 0.0;
  for (const auto& [name, s] : ops_) total += s.self_ms;
  return total;
}

std::vector<OpCall> OpProfile::SlowestCalls(size_t n) const {
  std::vector<OpCall> calls = calls_;
  const size_t keep = std::min(n, calls.size());
  std::partial_sort(calls.begin(), calls.begin() + static_cast<std::ptrdiff_t>(keep), calls.end(),
                    [](const OpCall& a, const OpCall& b) { return a.self_ms > b.self_ms; });
  calls.resize(keep);
  return calls;
}

}  // namespace rayfusion
