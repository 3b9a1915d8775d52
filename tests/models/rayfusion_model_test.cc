#include "models/rayfusion_model.h"

#include <gtest/gtest.h>

#include "config/config_tree.h"
#include "core/config.h"
#include "core/error.h"
#include "models/model_registry.h"
#include "support/fusion_gate_test_util.h"

namespace rayfusion {
namespace {

StepInput MakeInput(int64_t B, int64_t H, int64_t W, double x_m, uint64_t seed) {
  torch::manual_seed(seed);
  StepInput in;
  in.rgb = torch::rand({B, 3, H, W});
  in.sparse_depth_m = torch::where(torch::rand({B, 1, H, W}) < 0.05, torch::rand({B, 1, H, W}) * 8 + 0.5,
                                   torch::zeros({B, 1, H, W}));
  in.K = torch::tensor({{0.9 * W, 0.0, 0.5 * (W - 1)}, {0.0, 0.9 * W, 0.5 * (H - 1)}, {0.0, 0.0, 1.0}})
             .unsqueeze(0)
             .repeat({B, 1, 1});
  in.cam_to_world = torch::eye(4).unsqueeze(0).repeat({B, 1, 1});
  in.cam_to_world.index_put_({torch::indexing::Slice(), 0, 3}, x_m);
  return in;
}

void CopyWeights(const DepthVideoModel& from, const DepthVideoModel& to) {
  torch::NoGradGuard no_grad;
  auto dst = to->named_parameters();
  for (const auto& item : from->named_parameters()) dst[item.key()].copy_(item.value());
  auto dst_buffers = to->named_buffers();
  for (const auto& item : from->named_buffers()) dst_buffers[item.key()].copy_(item.value());
}

DepthVideoModel Build(const std::string& name, std::vector<std::string> overrides = {}) {
  Config cfg = DefaultConfig();
  cfg.Set("model.name", name);
  cfg.MergeOverrides(overrides);
  return BuildModel(cfg);
}

TEST(ModelRegistry, UnknownNameListsTheKnownOnes) {
  try {
    Build("rayfusion_nope");
    FAIL() << "no error";
  } catch (const Error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("rayfusion_nope"), std::string::npos) << what;
    for (const auto& name : ModelRegistry().Names()) EXPECT_NE(what.find(name), std::string::npos) << what;
  }
  EXPECT_EQ(ModelRegistry().Names().size(), 5u);
}

// The counts the docs print (docs/architecture.md, from `rayfusion info --variants-markdown`) are the
// registry entries' own: each must be what the built variant has.
TEST(ModelRegistry, EachVariantBuildsWithItsEntrysParameterCount) {
  ASSERT_EQ(ModelVariants().size(), ModelRegistry().Names().size());
  for (const ModelVariant& v : ModelVariants()) {
    ASSERT_TRUE(ModelRegistry().Contains(v.name)) << v.name;
    EXPECT_EQ(Build(v.name)->ParameterCounts().at("total"), v.parameters) << v.name;
    EXPECT_EQ(ModelRegistry().Description(v.name), v.description) << v.name;
    EXPECT_FALSE(v.stages.empty()) << v.name;
  }
}

TEST(ModelRegistry, EveryVariantIsWithinFivePercentOfThePaperBudget) {
  for (const auto& name : ModelRegistry().Names()) {
    const DepthVideoModel model = Build(name);
    const auto counts = model->ParameterCounts();
    const double paper = static_cast<double>(PaperParameterCount(name));
    const double total = static_cast<double>(counts.at("total"));
    EXPECT_NEAR(total / paper, 1.0, 0.05) << name << ": " << total;
    EXPECT_EQ(counts.at("cost_volume") + counts.at("fusion") + counts.at("regression") + counts.at("refinement"),
              counts.at("total"))
        << name;
    EXPECT_EQ(model->Name(), name);
  }
  EXPECT_EQ(Build("rayfusion_single_view")->ParameterCounts(), Build("rayfusion")->ParameterCounts());
  EXPECT_EQ(Build("rayfusion_no_fusion")->ParameterCounts().at("fusion"), 0);
  EXPECT_EQ(Build("rayfusion_no_spn")->ParameterCounts().at("refinement"), 0);
}

TEST(RayFusionModel, OutputShapesAtSeveralResolutionsIncludingPadding) {
  const DepthVideoModel model = Build("rayfusion");
  model->eval();
  torch::NoGradGuard no_grad;
  for (auto [H, W] : std::vector<std::pair<int64_t, int64_t>>{{32, 48}, {36, 52}, {34, 50}, {33, 47}}) {
    const StepInput in = MakeInput(2, H, W, 0.0, 1);
    FusionState state;
    for (int f = 0; f < 2; ++f) {
      const StepOutput out = model->Step(in, state);
      EXPECT_EQ(out.depth_m.sizes(), (std::vector<int64_t>{2, 1, H, W}));
      EXPECT_EQ(out.coarse_depth_m.sizes(), (std::vector<int64_t>{2, 1, H, W}));
      EXPECT_EQ(out.probabilities.sizes(), (std::vector<int64_t>{2, 16, H, W}));
      EXPECT_EQ(out.confidence.sizes(), (std::vector<int64_t>{2, 1, H, W}));
      EXPECT_EQ(out.state.volume.sizes(), (std::vector<int64_t>{2, 32, 16, (H + 3) / 4, (W + 3) / 4}));
      EXPECT_TRUE(torch::isfinite(out.depth_m).all().item<bool>());
      state = out.state;
    }
  }
}

TEST(RayFusionModel, ErrorModeAndBadInputsThrowNamingTheProblem) {
  const DepthVideoModel strict = Build("rayfusion", {"model.pad_mode=error"});
  auto message = [&](const DepthVideoModel& m, const StepInput& in) {
    try {
      m->Step(in, {});
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_NE(message(strict, MakeInput(1, 33, 48, 0, 1)).find("33 x 48"), std::string::npos);
  const DepthVideoModel model = Build("rayfusion_no_spn");
  StepInput in = MakeInput(1, 32, 48, 0, 1);
  in.sparse_depth_m = torch::zeros({1, 1, 16, 48});
  EXPECT_NE(message(model, in).find("sparse_depth_m"), std::string::npos);
  in = MakeInput(1, 32, 48, 0, 1);
  in.K = torch::eye(4).unsqueeze(0);
  EXPECT_NE(message(model, in).find("'K'"), std::string::npos);
  in = MakeInput(1, 32, 48, 0, 1);
  in.rgb = in.rgb.to(torch::kUInt8);
  EXPECT_NE(message(model, in).find("floating point"), std::string::npos);
  in = MakeInput(1, 32, 48, 0, 1);
  in.cam_to_world = torch::Tensor();
  EXPECT_NE(message(model, in).find("cam_to_world"), std::string::npos);
}

TEST(RayFusionModel, GradientsReachEveryParameterOverTwoSteps) {
  for (const std::string name : {"rayfusion", "rayfusion_convgru"}) {
    const DepthVideoModel model = Build(name);
    model->train();
    if (name == "rayfusion") {
      // NLSPN's last conv starts at zero, which blocks the gradient to the convs before it (and gamma);
      // give it the small weights one optimiser step would.
      torch::NoGradGuard no_grad;
      for (auto& item : model->named_parameters())
        if (item.key().find("refinement.conv_out") != std::string::npos) item.value().normal_(0.0, 0.01);
      // The fusion gate starts closed, which blocks the gradient to what is behind it; open it likewise.
      EXPECT_EQ(testing::OpenFusionGates(*model), 1);
    }
    const StepInput first = MakeInput(1, 32, 48, 0.0, 1);
    const StepInput second = MakeInput(1, 32, 48, 0.05, 2);
    const StepOutput out1 = model->Step(first, {});
    const StepOutput out2 = model->Step(second, out1.state);
    const torch::Tensor target = torch::full_like(out2.depth_m, 3.0);
    const torch::Tensor loss = (out1.depth_m - target).abs().mean() + (out2.depth_m - target).abs().mean();
    loss.backward();
    for (const auto& item : model->named_parameters()) {
      const std::string& key = item.key();
      const torch::Tensor& p = item.value();
      ASSERT_TRUE(p.grad().defined()) << name << " " << key;
      EXPECT_TRUE(torch::isfinite(p.grad()).all().item<bool>()) << name << " " << key;
      EXPECT_GT(p.grad().abs().sum().item<double>(), 0.0) << name << " " << key;
    }
  }
}

TEST(RayFusionModel, StateCarriesOverThreeFrames) {
  const DepthVideoModel model = Build("rayfusion");
  testing::OpenFusionGates(*model);  // closed, it would make every frame single-view
  const DepthVideoModel single = Build("rayfusion_single_view");
  CopyWeights(model, single);
  model->eval();
  single->eval();
  torch::NoGradGuard no_grad;
  FusionState state, single_state;
  std::vector<int64_t> shape;
  for (int f = 0; f < 3; ++f) {
    const StepInput in = MakeInput(1, 32, 48, 0.03 * f, 10 + f);
    const StepOutput out = model->Step(in, state);
    const StepOutput sv = single->Step(in, single_state);
    EXPECT_TRUE(out.state.cam_to_world.equal(in.cam_to_world));
    EXPECT_TRUE(out.state.valid.all().item<bool>());
    if (f == 0) {
      shape = out.state.volume.sizes().vec();
      EXPECT_LT((out.depth_m - sv.depth_m).abs().max().item<float>(), 1e-6) << "first frame must be single-view";
    } else {
      EXPECT_EQ(out.state.volume.sizes().vec(), shape);
      EXPECT_GT((out.depth_m - sv.depth_m).abs().max().item<float>(), 1e-6) << "frame " << f;
    }
    state = out.state;
    single_state = sv.state;
  }
  // An invalid state runs single-view.
  const StepInput in = MakeInput(1, 32, 48, 0.1, 20);
  FusionState invalid = state;
  invalid.valid = torch::zeros({1}, torch::kBool);
  EXPECT_LT((model->Step(in, invalid).depth_m - model->Step(in, {}).depth_m).abs().max().item<float>(), 1e-5);
}


TEST(RayFusionModel, RefinedDepthStaysWithinThePlaneRange) {
  const DepthVideoModel model = Build("rayfusion_single_view", {"model.depth_min_m=0.5", "model.depth_max_m=6"});
  model->eval();
  {
    // Strong negative affinities: the propagation extrapolates (centre weight > 1) and, unclamped, leaves
    // the planes' range within a few of its 18 iterations.
    torch::NoGradGuard no_grad;
    for (auto& item : model->named_parameters())
      if (item.key().find("refinement.conv_out") != std::string::npos) item.value().normal_(0.0, 3.0);
  }
  for (bool grad : {false, true}) {
    torch::AutoGradMode mode(grad);  // the CPU kernel (no grad) and the torch ops (grad)
    const StepOutput out = model->Step(MakeInput(1, 32, 48, 0.0, 3), {});
    EXPECT_GE(out.depth_m.min().item<double>(), 0.5 - 1e-6) << "grad " << grad;
    EXPECT_LE(out.depth_m.max().item<double>(), 6.0 + 1e-5) << "grad " << grad;
  }
}

TEST(RayFusionModel, EncoderDepthUnitsAndBlocksAreOptions) {
  const DepthVideoModel base = Build("rayfusion_no_fusion");
  const DepthVideoModel normalized = Build("rayfusion_no_fusion", {"model.cost_volume.encoder_depth_input=normalized"});
  const DepthVideoModel deeper = Build("rayfusion_no_fusion", {"model.cost_volume.encoder_blocks=2"});
  EXPECT_EQ(base->ParameterCounts().at("total"), normalized->ParameterCounts().at("total"));
  // A second basic block per stage: 2 x (3x3 convs + BN) at each of the widths 32, 64, 128.
  int64_t extra = 0;
  for (int64_t c : {32, 64, 128}) extra += 2 * (9 * c * c + 2 * c);
  EXPECT_EQ(deeper->ParameterCounts().at("total") - base->ParameterCounts().at("total"), extra);
  EXPECT_TRUE(deeper->named_parameters().contains("cost_volume.encoder.layer3.1.conv2.weight"));
  // The same weights read the sparse depth in other units (metres by default), so the output differs. (The
  // computation is deterministic: equal inputs would give bit-equal outputs; at random initialisation the
  // difference is small, ~1e-4 m, so the bound only has to exceed float rounding.)
  CopyWeights(base, normalized);
  base->eval();
  normalized->eval();
  torch::NoGradGuard no_grad;
  const StepInput in = MakeInput(1, 32, 48, 0.0, 4);
  EXPECT_GT((base->Step(in, {}).depth_m - normalized->Step(in, {}).depth_m).abs().max().item<double>(), 1e-5);
  EXPECT_THROW(Build("rayfusion", {"model.cost_volume.encoder_depth_input=feet"}), ConfigError);
}

}  // namespace
}  // namespace rayfusion
