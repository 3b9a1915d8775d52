#include "models/ray_fusion_stage.h"

#include <gtest/gtest.h>

#include "core/config.h"
#include "core/error.h"
#include "support/fusion_gate_test_util.h"

namespace rayfusion {
namespace {

using torch::indexing::Slice;

TEST(RayAttention, ScoresAreRaysTimesHeadsTimesDSquared) {
  RayAttention attention(32, 4, 0.0);
  EXPECT_EQ(attention->ScoreBytes(12288, 16), 12288LL * 4 * 16 * 16 * 4);
  EXPECT_THROW(RayAttention(32, 5, 0.0), Error);
}

// Both paths of the attention core: torch ops (gradients on) and the inference kernel (InferenceMode).
template <typename Fn>
void ForBothAttentionPaths(Fn fn) {
  fn("torch ops");
  torch::InferenceMode guard;
  fn("inference kernel");
}

// The stage of options `o` in eval mode with its fusion gates open: as after training (closed, the previous
// ray would add nothing).
RayFusion OpenedFusion(const RayFusionOptions& o) {
  RayFusion fusion(o);
  testing::OpenFusionGates(*fusion);
  fusion->eval();
  return fusion;
}

TEST(RayAttention, MaskedKeysAreIgnored) {
  ForBothAttentionPaths([](const char* path) {
    torch::manual_seed(1);
    RayAttention attention(8, 2, 0.0);
    const torch::Tensor q = torch::randn({1, 5, 3, 8});  // B x D x P x C
    torch::Tensor kv = torch::randn({1, 5, 3, 8});
    torch::Tensor mask = torch::ones({1, 5, 3}, torch::kBool);
    mask.index_put_({0, 4}, false);
    const torch::Tensor before = attention->forward(q, kv, kv, mask);
    kv.index_put_({0, 4}, torch::randn({3, 8}) * 100);
    const torch::Tensor after = attention->forward(q, kv, kv, mask);
    EXPECT_LT((before - after).abs().max().item<float>(), 1e-5) << path;
  });
}

TEST(RayFusion, RaysDoNotLeakIntoEachOther) {
  ForBothAttentionPaths([](const char* path) {
    torch::manual_seed(2);
    RayFusionOptions o;
    RayFusion fusion = OpenedFusion(o);
    const int64_t N = 20, D = 16, C = o.channels;
    torch::Tensor cur = torch::randn({1, D, N, C}), prev = torch::randn({1, D, N, C});
    const torch::Tensor mask = torch::rand({1, D, N}) > 0.3;
    const torch::Tensor base = fusion->FuseRays(cur, prev, mask);
    cur.index_put_({0, Slice(), 7}, torch::randn({D, C}));
    prev.index_put_({0, Slice(), 7}, torch::randn({D, C}));
    const torch::Tensor changed = fusion->FuseRays(cur, prev, mask);
    torch::Tensor diff = (changed - base).abs().amax({0, 1, 3});  // per ray
    EXPECT_GT(diff[7].item<float>(), 1e-3) << path;
    diff.index_put_({7}, 0.0);
    EXPECT_EQ(diff.max().item<float>(), 0.0f) << path;
  });
}

TEST(RayFusion, InferencePathMatchesTheTorchOps) {
  // Inference runs the attention kernel and the feed-forward a few planes at a time, in place; training
  // the torch ops on the whole volume. B = 2 makes the plane chunks strided.
  torch::manual_seed(5);
  RayFusionOptions o;
  RayFusion fusion = OpenedFusion(o);
  const int64_t B = 2, N = 23, D = 16, C = o.channels;
  const torch::Tensor cur = torch::randn({B, D, N, C}), prev = torch::randn({B, D, N, C});
  const torch::Tensor mask = torch::rand({B, D, N}) > 0.3;
  std::vector<torch::Tensor> single, fused;
  ForBothAttentionPaths([&](const char*) {
    single.push_back(fusion->FuseRays(cur, torch::Tensor(), torch::Tensor()).clone());
    fused.push_back(fusion->FuseRays(cur, prev, mask).clone());
  });
  EXPECT_LT((single[0].detach() - single[1]).abs().max().item<float>(), 1e-5);
  EXPECT_LT((fused[0].detach() - fused[1]).abs().max().item<float>(), 1e-5);
  EXPECT_GT((fused[1] - single[1]).abs().max().item<float>(), 1e-3);
}

TEST(RayFusion, AfterTheContextConvsOnlyRaysInTheReceptiveFieldChange) {
  torch::manual_seed(3);
  RayFusionOptions o;  // 2 pseudo-3D convs with 3x3 spatial kernels: receptive radius 2 pixels
  RayFusion fusion = OpenedFusion(o);
  const int64_t h = 9, w = 11;
  torch::Tensor cur = torch::randn({1, o.channels, 16, h, w});
  torch::Tensor prev = torch::randn({1, o.channels, 16, h, w});
  const torch::Tensor mask = torch::ones({1, 1, 16, h, w});
  const torch::Tensor base = fusion->forward(cur, prev, mask);
  cur.index_put_({0, Slice(), Slice(), 4, 5}, torch::randn({o.channels, 16}));
  const torch::Tensor changed = fusion->forward(cur, prev, mask);
  const torch::Tensor diff = (changed - base).abs().amax({0, 1, 2});  // h x w
  for (int64_t y = 0; y < h; ++y) {
    for (int64_t x = 0; x < w; ++x) {
      const bool inside = std::abs(y - 4) <= 2 && std::abs(x - 5) <= 2;
      if (!inside) {
        EXPECT_EQ(diff[y][x].item<float>(), 0.0f) << y << "," << x;
      }
    }
  }
  EXPECT_GT(diff[4][5].item<float>(), 1e-3);
}

TEST(RayFusion, RaysWithoutValidPreviousVoxelsTakeTheSingleViewPath) {
  torch::manual_seed(4);
  RayFusionOptions o;
  RayFusion fusion = OpenedFusion(o);
  const torch::Tensor cur = torch::randn({1, o.channels, 16, 4, 5});
  const torch::Tensor prev = torch::randn({1, o.channels, 16, 4, 5});
  torch::Tensor mask = torch::ones({1, 1, 16, 4, 5});
  mask.index_put_({0, 0, Slice(), 1, 2}, 0.0);
  const torch::Tensor single = fusion->forward(cur);
  const torch::Tensor fused = fusion->forward(cur, prev, mask);
  EXPECT_LT((fused.index({0, Slice(), Slice(), 1, 2}) - single.index({0, Slice(), Slice(), 1, 2})).abs().max().item<float>(),
            1e-5);
  EXPECT_GT((fused - single).abs().max().item<float>(), 1e-3);
}

TEST(RayFusion, GatedCrossAttentionStartsAsTheSingleViewPathAndLearnsItsGate) {
  torch::manual_seed(5);
  RayFusionOptions o;
  o.gated = true;
  RayFusion fusion(o);
  fusion->eval();
  const torch::Tensor cur = torch::randn({1, o.channels, 16, 4, 5});
  const torch::Tensor prev = torch::randn({1, o.channels, 16, 4, 5});
  const torch::Tensor mask = torch::ones({1, 1, 16, 4, 5});
  ForBothAttentionPaths([&](const char* path) {
    EXPECT_EQ((fusion->forward(cur, prev, mask) - fusion->forward(cur)).abs().max().item<float>(), 0.0f)
        << path << ": the gate starts closed";
  });
  // The loss reaches the gate (and through it, once open, the cross-attention).
  fusion->forward(cur, prev, mask).square().sum().backward();
  torch::Tensor gate;
  for (const auto& p : fusion->named_parameters()) {
    if (p.key() == "cross_gate") gate = p.value();
  }
  ASSERT_TRUE(gate.defined()) << "the gate is a parameter named cross_gate";
  ASSERT_TRUE(gate.grad().defined());
  EXPECT_GT(gate.grad().abs().max().item<float>(), 1e-6);
  {
    torch::NoGradGuard no_grad;
    gate.fill_(0.5);
  }
  ForBothAttentionPaths([&](const char* path) {
    torch::NoGradGuard no_grad;
    EXPECT_GT((fusion->forward(cur, prev, mask) - fusion->forward(cur)).abs().max().item<float>(), 1e-3)
        << path << ": an open gate lets the previous ray in";
  });
  RayFusionOptions plain;
  plain.gated = false;
  EXPECT_EQ(static_cast<int64_t>(fusion->parameters().size()), static_cast<int64_t>(RayFusion(plain)->parameters().size()) - 1)
      << "the post-norm's weight and bias give way to one gate";
}

TEST(RayFusion, PreviousResidualCarriesTheSamePlaneOfValidVoxelsOnly) {
  ForBothAttentionPaths([](const char* path) {
    torch::manual_seed(6);
    RayFusionOptions o;
    o.previous_residual = true;
    RayFusion fusion = OpenedFusion(o);  // the same-plane path goes through the gate
    {
      // Without the attention outputs, what the previous ray brings goes through the same-plane path alone.
      torch::NoGradGuard no_grad;
      int zeroed = 0;
      for (auto& p : fusion->named_parameters()) {
        const std::string& name = p.key();
        if (name.rfind("cross_attention.out_proj.", 0) == 0 || name.rfind("previous_self_attention.out_proj.", 0) == 0) {
          p.value().zero_();
          ++zeroed;
        }
      }
      ASSERT_EQ(zeroed, 4);
    }
    const int64_t N = 6, D = 16, C = o.channels;
    const torch::Tensor cur = torch::randn({1, D, N, C});
    torch::Tensor prev = torch::randn({1, D, N, C});
    torch::Tensor mask = torch::ones({1, D, N}, torch::kBool);
    mask.index_put_({0, 9, 2}, false);
    const torch::Tensor base = fusion->FuseRays(cur, prev, mask);
    prev.index_put_({0, 5, 2}, torch::randn({C}));  // a valid voxel: plane 5 of ray 2 changes, nothing else
    prev.index_put_({0, 9, 2}, torch::randn({C}));  // an invalid voxel: nothing changes
    torch::Tensor diff = (fusion->FuseRays(cur, prev, mask) - base).abs().amax(3)[0];  // D x N
    EXPECT_GT(diff[5][2].item<float>(), 1e-3) << path;
    diff.index_put_({5, 2}, 0.0);
    EXPECT_EQ(diff.max().item<float>(), 0.0f) << path;
  });
  RayFusionOptions o;
  o.previous_residual = false;
  const int64_t without = RayFusion(o)->parameters().size();
  o.previous_residual = true;
  EXPECT_EQ(static_cast<int64_t>(RayFusion(o)->parameters().size()), without + 2) << "one C x C linear more";
}

}  // namespace
}  // namespace rayfusion
