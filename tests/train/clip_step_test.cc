#include "train/clip_step.h"

#include <gtest/gtest.h>

#include "config/config_tree.h"
#include "core/config.h"
#include "core/error.h"
#include "core/option_binder.h"
#include "models/model_registry.h"
#include "support/fusion_gate_test_util.h"

namespace rayfusion {
namespace {

// A small clip of a camera moving sideways (so every frame after the first is fused).
std::vector<StepInput> MakeClip(int64_t T, int64_t H, int64_t W, std::vector<torch::Tensor>* gt) {
  torch::manual_seed(11);
  std::vector<StepInput> clip;
  for (int64_t t = 0; t < T; ++t) {
    StepInput in;
    in.rgb = torch::rand({1, 3, H, W});
    gt->push_back(torch::rand({1, 1, H, W}) * 4 + 1);
    in.sparse_depth_m = torch::where(torch::rand({1, 1, H, W}) < 0.1, gt->back(), torch::zeros({1, 1, H, W}));
    in.K = torch::tensor({{0.9 * W, 0.0, 0.5 * (W - 1)}, {0.0, 0.9 * W, 0.5 * (H - 1)}, {0.0, 0.0, 1.0}}).unsqueeze(0);
    in.cam_to_world = torch::eye(4).unsqueeze(0);
    in.cam_to_world.index_put_({0, 0, 3}, 0.05 * static_cast<double>(t));
    clip.push_back(in);
  }
  return clip;
}

struct Gradients {
  std::vector<torch::Tensor> grads;
  std::vector<torch::Tensor> buffers;
  ClipStepResult result;
};

class ClipStepTest : public ::testing::Test {
 protected:
  // `open_gates`: the fusion gates as after training (testing::OpenFusionGates); closed (their initial
  // value), the carried state changes no output and passes no gradient.
  void Build(std::vector<std::string> overrides, bool open_gates = false) {
    Config cfg = DefaultConfig();
    overrides.push_back("model.spn.iterations=2");
    overrides.push_back("model.depth_max_m=6");
    cfg.MergeOverrides(overrides);
    torch::manual_seed(5);
    model_ = BuildModel(cfg);
    if (open_gates) ASSERT_GT(testing::OpenFusionGates(*model_), 0);
    model_->train();
    planes_ = std::make_unique<DepthPlanes>(DepthPlanes::FromConfig(cfg));
    loss_ = RayFusionLoss(*planes_, ReadOptions<LossWeights>(cfg));
    torch::NoGradGuard no_grad;
    for (const auto& b : model_->buffers()) initial_buffers_.push_back(b.clone());
  }

  // The starting buffers again and no gradients: every run starts from the same state.
  void Reset() {
    {
      torch::NoGradGuard no_grad;
      size_t i = 0;
      for (auto& b : model_->buffers()) b.copy_(initial_buffers_[i++]);
    }
    for (auto& p : model_->parameters()) p.mutable_grad() = torch::Tensor();
  }

  // The gradients one clip step leaves in the parameters, from the same weights and buffers every time.
  Gradients Run(const ClipStepOptions& options, bool diagnose = false) {
    Reset();
    std::vector<torch::Tensor> gt;
    const auto clip = MakeClip(3, 32, 48, &gt);
    torch::manual_seed(21);  // dropout draws, where on
    Gradients g;
    g.result = ForwardBackwardClip(*model_, *loss_, *planes_, clip, gt, options, diagnose);
    for (const auto& p : model_->parameters()) g.grads.push_back(p.grad().defined() ? p.grad().clone() : torch::zeros_like(p));
    for (const auto& b : model_->buffers()) g.buffers.push_back(b.clone());
    return g;
  }

  static void ExpectSame(const Gradients& a, const Gradients& b, const char* what) {
    ASSERT_EQ(a.grads.size(), b.grads.size());
    double max_grad = 0.0;
    for (const auto& g : a.grads) max_grad = std::max(max_grad, g.abs().max().item<double>());
    ASSERT_GT(max_grad, 0.0) << what << ": no gradient at all";
    for (size_t i = 0; i < a.grads.size(); ++i)
      EXPECT_TRUE(torch::allclose(a.grads[i], b.grads[i], 1e-4, 1e-5 * max_grad))
          << what << ": gradient " << i << " differs by " << (a.grads[i] - b.grads[i]).abs().max().item<double>();
    for (size_t i = 0; i < a.buffers.size(); ++i)
      EXPECT_TRUE(torch::allclose(a.buffers[i], b.buffers[i], 1e-5, 1e-6)) << what << ": buffer " << i;
    for (const auto& [k, v] : a.result.terms) EXPECT_NEAR(v, b.result.terms.at(k), 1e-4 * std::abs(v) + 1e-6) << what << " " << k;
  }

  DepthVideoModel model_{nullptr};
  RayFusionLoss loss_{nullptr};
  std::unique_ptr<DepthPlanes> planes_;
  std::vector<torch::Tensor> initial_buffers_;
};

// With sample accumulation on, the clip's later frames see the earlier frames' samples only when
// train.accumulate_samples says so; the first frame never does.
TEST_F(ClipStepTest, CarriesTheSamplesBetweenFramesOnlyWhenAskedTo) {
  Build({"model.sample_accumulation.max_age_frames=4"}, /*open_gates=*/true);
  ClipStepOptions own, carried;
  own.detach_state = carried.detach_state = true;
  carried.accumulate_samples = true;
  const Gradients a = Run(own), b = Run(carried);
  Build({}, /*open_gates=*/true);
  const Gradients plain = Run(own);
  ASSERT_EQ(a.result.frame_terms.size(), 3u);
  for (size_t t = 0; t < 3; ++t) {
    EXPECT_NEAR(a.result.frame_terms[t].at("total"), plain.result.frame_terms[t].at("total"), 1e-6) << "frame " << t;
    if (t == 0) {
      EXPECT_NEAR(b.result.frame_terms[t].at("total"), a.result.frame_terms[t].at("total"), 1e-6);
    } else {
      EXPECT_GT(std::abs(b.result.frame_terms[t].at("total") - a.result.frame_terms[t].at("total")), 1e-4) << "frame " << t;
    }
  }
  Config cfg = DefaultConfig();
  EXPECT_FALSE(ReadOptions<ClipStepOptions>(cfg).accumulate_samples);
  cfg.MergeOverrides({"train.accumulate_samples=true"});
  EXPECT_TRUE(ReadOptions<ClipStepOptions>(cfg).accumulate_samples);
}

TEST_F(ClipStepTest, RecomputingEachFrameGivesTheGradientsOfTheWholeGraph) {
  Build({}, /*open_gates=*/true);
  ClipStepOptions plain, recompute;
  recompute.recompute = Recompute::kFrame;
  const Gradients a = Run(plain);
  const Gradients b = Run(recompute);
  ExpectSame(a, b, "recompute=frame");
  EXPECT_EQ(a.result.fused, (std::vector<bool>{false, true, true}));
  EXPECT_EQ(b.result.frame_terms.size(), 3u);
  // The gradient crosses frames: detaching the state changes it, by far more than rounding (with the state
  // cut, e.g. detached inside the step, the two would agree to ~1e-7 of the largest gradient).
  ClipStepOptions detached;
  detached.detach_state = true;
  const Gradients c = Run(detached);
  double difference = 0.0, largest = 0.0;
  for (size_t i = 0; i < a.grads.size(); ++i) {
    difference = std::max(difference, (a.grads[i] - c.grads[i]).abs().max().item<double>());
    largest = std::max(largest, a.grads[i].abs().max().item<double>());
  }
  EXPECT_GT(difference, 1e-3 * largest) << "largest gradient " << largest;
}

TEST_F(ClipStepTest, RecomputationReplaysTheDropoutDraws) {
  Build({"model.fusion.dropout=0.2"});
  ClipStepOptions plain, recompute;
  recompute.recompute = Recompute::kFrame;
  ExpectSame(Run(plain), Run(recompute), "recompute=frame with dropout");
}

TEST_F(ClipStepTest, ADetachedStateBackPropagatesEachFrameAsOneBackwardOfTheSumWould) {
  Build({});
  ClipStepOptions detached;
  detached.detach_state = true;
  const Gradients a = Run(detached, /*diagnose=*/true);
  EXPECT_EQ(a.result.diagnostics.size(), 3u);
  // The reference: the frames' losses summed over a clip whose state is detached, one backward.
  Reset();
  std::vector<torch::Tensor> gt;
  const auto clip = MakeClip(3, 32, 48, &gt);
  FusionState state;
  torch::Tensor total;
  for (size_t t = 0; t < clip.size(); ++t) {
    StepOutput out = model_->Step(clip[t], state);
    const LossTerms terms = loss_->forward(out.coarse_depth_m, out.depth_m, out.probabilities, gt[t], true);
    total = total.defined() ? total + terms.total : terms.total;
    state = out.state;
    state.volume = state.volume.detach();
  }
  total.backward();
  Gradients b;
  for (const auto& p : model_->parameters()) b.grads.push_back(p.grad().defined() ? p.grad().clone() : torch::zeros_like(p));
  for (const auto& buf : model_->buffers()) b.buffers.push_back(buf.clone());
  b.result = a.result;
  ExpectSame(a, b, "detach_state");
}

TEST(ClipStep, ParsesTheRecomputeModesAndRefusesEmptyClips) {
  EXPECT_EQ(ParseRecompute("none"), Recompute::kNone);
  EXPECT_EQ(ParseRecompute("frame"), Recompute::kFrame);
  EXPECT_THROW(ParseRecompute("layer"), Error);
  Config cfg = DefaultConfig();
  cfg.Set("model.spn.iterations", int64_t{2});
  DepthVideoModel model = BuildModel(cfg);
  RayFusionLoss loss(DepthPlanes::FromConfig(cfg), ReadOptions<LossWeights>(cfg));
  const DepthPlanes planes = DepthPlanes::FromConfig(cfg);
  EXPECT_THROW(ForwardBackwardClip(*model, *loss, planes, {}, {}, ClipStepOptions{}), Error);
}

}  // namespace
}  // namespace rayfusion
