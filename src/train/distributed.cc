#include "train/distributed.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstdlib>

#include "core/config.h"
#include "core/error.h"
#include "core/option_binder.h"

#ifdef RAYFUSION_WITH_DISTRIBUTED
// The c10d headers compile their Gloo parts only with this macro (Torch's CMake flags usually set it).
#ifndef USE_C10D_GLOO
#define USE_C10D_GLOO
#endif
#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>
#endif

namespace rayfusion {

namespace {

std::vector<torch::Tensor> ParametersAndBuffers(torch::nn::Module& model, bool include_buffers) {
  std::vector<torch::Tensor> all = model.parameters();
  if (include_buffers)
    for (const auto& b : model.buffers()) all.push_back(b);
  return all;
}

}  // namespace

#ifdef RAYFUSION_WITH_DISTRIBUTED

bool DistributedAvailable() { return true; }

struct DistributedContext::Impl {
  c10::intrusive_ptr<c10d::TCPStore> store;
  c10::intrusive_ptr<c10d::ProcessGroupGloo> group;
  std::chrono::milliseconds timeout{60000};
};

namespace {

class GroupReducer : public BatchNormReducer {
 public:
  explicit GroupReducer(DistributedContext* context) : context_(context) {}
  void SumInPlace(torch::Tensor& t) override { context_->AllReduceSum(t, "synchronous BatchNorm all-reduce"); }

 private:
  DistributedContext* context_;
};

std::chrono::milliseconds Milliseconds(double seconds) {
  return std::chrono::milliseconds(static_cast<int64_t>(seconds * 1000));
}

}  // namespace

DistributedContext::DistributedContext(const DistributedOptions& options)
    : options_(options), impl_(std::make_unique<Impl>()) {
  RAYFUSION_CHECK(options_.world_size >= 1 && options_.rank >= 0 && options_.rank < options_.world_size,
                  "distributed: rank ", options_.rank, " of world size ", options_.world_size, " is invalid");
  if (options_.world_size == 1) return;
  impl_->timeout = Milliseconds(options_.timeout_s);
  const std::string where = StrCat(options_.master_addr, ":", options_.master_port);
  try {
    c10d::TCPStoreOptions store_options;
    store_options.port = static_cast<uint16_t>(options_.master_port);
    store_options.isServer = options_.rank == 0;
    store_options.numWorkers = static_cast<size_t>(options_.world_size);
    store_options.waitWorkers = true;
    store_options.timeout = impl_->timeout;
    impl_->store = c10::make_intrusive<c10d::TCPStore>(options_.master_addr, store_options);
    auto group_options = c10d::ProcessGroupGloo::Options::create(impl_->timeout);
    // The interface: GLOO_SOCKET_IFNAME when set (as in PyTorch), the loopback on one machine, else the
    // one this host's name resolves to.
    const char* ifname = std::getenv("GLOO_SOCKET_IFNAME");
    if (ifname != nullptr && *ifname != '\0')
      group_options->devices.push_back(c10d::ProcessGroupGloo::createDeviceForInterface(ifname));
    else if (options_.master_addr == "127.0.0.1" || options_.master_addr == "localhost")
      group_options->devices.push_back(c10d::ProcessGroupGloo::createDeviceForHostname("127.0.0.1"));
    else
      group_options->devices.push_back(c10d::ProcessGroupGloo::createDefaultDevice());
    group_options->threads = 1;  // one collective at a time: the trainer never overlaps them
    impl_->group = c10::make_intrusive<c10d::ProcessGroupGloo>(impl_->store, options_.rank, options_.world_size,
                                                                group_options);
  } catch (const std::exception& e) {
    Fail("distributed: rank ", options_.rank, " of ", options_.world_size, " could not join the group at ", where,
         " within train.distributed.timeout_s = ", options_.timeout_s, " s (is every rank started, MASTER_ADDR / ",
         "MASTER_PORT the same everywhere and the port free?): ", e.what());
  }
  spdlog::info("distributed: rank {} of {} joined the Gloo group at {}", options_.rank, options_.world_size, where);
}

DistributedContext::~DistributedContext() = default;

namespace {
[[noreturn]] void CollectiveFailed(const DistributedOptions& o, const char* what, const std::exception& e) {
  // Of two ranks, the one that failed is the other: name it.
  const std::string who = o.world_size == 2 ? StrCat("the peer, rank ", 1 - o.rank, ",") : std::string("another rank");
  Fail("distributed: rank ", o.rank, " of ", o.world_size, ": ", what, " failed (", who,
       " died, its link went down, or it did not answer within train.distributed.timeout_s = ", o.timeout_s,
       " s; group at ", o.master_addr, ":", o.master_port, "): ", e.what());
}
}  // namespace

void DistributedContext::AllReduceSum(torch::Tensor& t, const char* what) {
  if (options_.world_size == 1) return;
  RAYFUSION_CHECK(t.is_contiguous(), "distributed: ", what, ": all-reduce of a non-contiguous tensor");
  std::vector<at::Tensor> tensors{t};
  try {
    impl_->group->allreduce(tensors, c10d::AllreduceOptions{})->wait(impl_->timeout);
  } catch (const std::exception& e) {
    CollectiveFailed(options_, what, e);
  }
}

void DistributedContext::Broadcast(torch::Tensor& t, const char* what) {
  if (options_.world_size == 1) return;
  RAYFUSION_CHECK(t.is_contiguous(), "distributed: ", what, ": broadcast of a non-contiguous tensor");
  std::vector<at::Tensor> tensors{t};
  c10d::BroadcastOptions opts;
  opts.rootRank = 0;
  try {
    impl_->group->broadcast(tensors, opts)->wait(impl_->timeout);
  } catch (const std::exception& e) {
    CollectiveFailed(options_, what, e);
  }
}

void DistributedContext::MainOnly(const std::function<void()>& fn, const char* what) {
  if (options_.world_size == 1) return fn();
  const std::string key = StrCat("rayfusion/main_only/", main_only_calls_++);
  if (is_main()) {
    fn();
    // Then wait for every rank to have seen it: rank 0 may exit next, taking the store with it.
    std::vector<std::string> acks;
    for (int r = 1; r < options_.world_size; ++r) acks.push_back(StrCat(key, "/ack/", r));
    try {
      impl_->store->set(key, std::vector<uint8_t>{1});
      impl_->store->wait(acks, impl_->timeout);
    } catch (const std::exception& e) {
      CollectiveFailed(options_, StrCat("the end of rank 0's ", what).c_str(), e);
    }
    return;
  }
  try {
    impl_->store->wait({key}, Milliseconds(options_.main_wait_s));
    impl_->store->set(StrCat(key, "/ack/", options_.rank), std::vector<uint8_t>{1});
  } catch (const std::exception& e) {
    Fail("distributed: rank ", options_.rank, " of ", options_.world_size, ": waiting for rank 0's ", what,
         " failed (rank 0 died, or took longer than train.distributed.main_wait_s = ", options_.main_wait_s,
         " s): ", e.what());
  }
}

std::shared_ptr<BatchNormReducer> DistributedContext::MakeBatchNormReducer() {
  return std::make_shared<GroupReducer>(this);
}

#else  // !RAYFUSION_WITH_DISTRIBUTED

bool DistributedAvailable() { return false; }

struct DistributedContext::Impl {};

DistributedContext::DistributedContext(const DistributedOptions& options) : options_(options) {
  RAYFUSION_CHECK(options_.world_size == 1, "distributed training (WORLD_SIZE = ", options_.world_size,
                  " or --nproc > 1) needs Gloo, but this binary was built without it: install libgloo-dev and "
                  "reconfigure with -DRAYFUSION_WITH_DISTRIBUTED=ON");
}
DistributedContext::~DistributedContext() = default;
void DistributedContext::AllReduceSum(torch::Tensor&, const char*) {}
void DistributedContext::Broadcast(torch::Tensor&, const char*) {}
void DistributedContext::MainOnly(const std::function<void()>& fn, const char*) { fn(); }
std::shared_ptr<BatchNormReducer> DistributedContext::MakeBatchNormReducer() { return nullptr; }

#endif  // RAYFUSION_WITH_DISTRIBUTED

void DistributedContext::BroadcastParameters(torch::nn::Module& model) {
  if (options_.world_size == 1) return;
  torch::NoGradGuard no_grad;
  const std::vector<torch::Tensor> all = ParametersAndBuffers(model, true);
  // One collective per dtype (buffers hold an int64 counter).
  for (const auto dtype : {torch::kFloat, torch::kDouble, torch::kLong}) {
    std::vector<torch::Tensor> group;
    for (const auto& t : all)
      if (t.scalar_type() == dtype) group.push_back(t);
    if (group.empty()) continue;
    torch::Tensor flat = at::flatten_dense_tensors(group);
    Broadcast(flat, "broadcast of rank 0's weights");
    const auto parts = at::unflatten_dense_tensors(flat, group);
    for (size_t i = 0; i < group.size(); ++i) group[i].copy_(parts[i]);
  }
}

std::vector<double> DistributedContext::AllReduceGradients(torch::nn::Module& model,
                                                           const std::vector<double>& scalars) {
  if (options_.world_size == 1) return scalars;
  torch::NoGradGuard no_grad;
  std::vector<torch::Tensor> grads;
  for (const auto& p : model.parameters())
    if (p.grad().defined()) grads.push_back(p.mutable_grad());
  // The scalars ride along in float: they are for logs and flags, not for the optimiser.
  std::vector<torch::Tensor> parts = grads;
  parts.push_back(torch::tensor(std::vector<float>(scalars.begin(), scalars.end()), torch::kFloat));
  torch::Tensor flat = at::flatten_dense_tensors(parts);
  AllReduceSum(flat, "gradient all-reduce");
  flat.div_(options_.world_size);
  const auto averaged = at::unflatten_dense_tensors(flat, parts);
  for (size_t i = 0; i < grads.size(); ++i) grads[i].copy_(averaged[i]);
  const torch::Tensor s = averaged.back().to(torch::kDouble).contiguous();
  return std::vector<double>(s.data_ptr<double>(), s.data_ptr<double>() + s.numel());
}

double DistributedContext::MaxDifferenceFromMain(torch::nn::Module& model, bool include_buffers) {
  if (options_.world_size == 1) return 0.0;
  torch::NoGradGuard no_grad;
  std::vector<torch::Tensor> mine;
  for (const auto& t : ParametersAndBuffers(model, include_buffers)) mine.push_back(t.to(torch::kDouble));
  torch::Tensor flat = at::flatten_dense_tensors(mine);
  torch::Tensor main = flat.clone();
  Broadcast(main, "weight comparison with rank 0");
  // The largest difference anywhere: a sum of per-rank maxima bounds it and is 0 exactly when all agree.
  torch::Tensor diff = (flat - main).abs().max().reshape({1});
  AllReduceSum(diff, "weight comparison with rank 0");
  return diff.item<double>();
}

}  // namespace rayfusion
