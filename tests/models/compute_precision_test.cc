#include "models/compute_precision.h"

#include <gtest/gtest.h>

#include "config/config_tree.h"
#include "core/config.h"
#include "core/error.h"
#include "core/system_info.h"
#include "models/model_registry.h"
#include "models/rayfusion_model.h"
#include "models/unet3d.h"
#include "support/fusion_gate_test_util.h"

namespace rayfusion {
namespace {

namespace F = torch::nn::functional;

#define SKIP_WITHOUT_BF16()                                                                           \
  if (GetSystemInfo().bf16 == "no") GTEST_SKIP() << "this CPU has no AVX-512: system.precision=bf16 " \
                                                    "is refused here (SetComputePrecision)"

double RelativeError(const torch::Tensor& got, const torch::Tensor& expected) {
  return ((got - expected).abs().max() / expected.abs().max().clamp_min(1e-12)).item<double>();
}

// A random frame: RGB, 5 % sparse depth in 0.5-5.5 m, a pinhole camera, the pose moved x_m sideways.
StepInput RandomFrame(int64_t H, int64_t W, double x_m = 0.0) {
  StepInput in;
  in.rgb = torch::rand({1, 3, H, W});
  in.sparse_depth_m = torch::where(torch::rand({1, 1, H, W}) < 0.05, torch::rand({1, 1, H, W}) * 5 + 0.5,
                                   torch::zeros({1, 1, H, W}));
  in.K = torch::tensor({{0.9 * W, 0.0, 0.5 * (W - 1)}, {0.0, 0.9 * W, 0.5 * (H - 1)}, {0.0, 0.0, 1.0}}).unsqueeze(0);
  in.cam_to_world = torch::eye(4).unsqueeze(0);
  in.cam_to_world[0][0][3] = x_m;
  return in;
}

TEST(ComputePrecision, NamesAndErrors) {
  EXPECT_EQ(ParseComputePrecision("fp32"), ComputePrecision::kFp32);
  EXPECT_EQ(ParseComputePrecision("bf16"), ComputePrecision::kBf16);
  EXPECT_EQ(ComputePrecisionName(ComputePrecision::kBf16), "bf16");
  EXPECT_EQ(ParseComputePrecision("auto"),
            GetSystemInfo().bf16 == "native" ? ComputePrecision::kBf16 : ComputePrecision::kFp32);
  try {
    ParseComputePrecision("fp16");
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("system.precision"), std::string::npos) << e.what();
  }
  EXPECT_EQ(GetComputePrecision(), ComputePrecision::kFp32);  // the default
}

TEST(ComputePrecision, Fp32IsExactlyTheTorchConvolution) {
  torch::manual_seed(1);
  const torch::Tensor x = torch::randn({2, 5, 9, 11}), w = torch::randn({7, 5, 3, 3}), b = torch::randn({7});
  const auto o = F::Conv2dFuncOptions().padding(1).bias(b);
  EXPECT_TRUE(PrecisionConv2d(x, w, o).equal(F::conv2d(x, w, o)));
}

// The small width-1-kernel convs that run with their columns as the batch (the depth-axis half of a
// pseudo-3D conv at the coarsest level): the same values and gradients as F::conv2d, channels-last in
// channels-last out, and strided or padded kernels along H too.
TEST(ComputePrecision, SmallDepthAxisConvolutionIsTheTorchConvolutionWithItsGradients) {
  torch::manual_seed(2);
  for (const auto& o : {F::Conv2dFuncOptions().padding({1, 0}), F::Conv2dFuncOptions().stride({2, 1}).padding({1, 0})}) {
    const torch::Tensor x0 = torch::randn({1, 6, 4, 48}).contiguous(at::MemoryFormat::ChannelsLast);
    const torch::Tensor w0 = torch::randn({5, 6, 3, 1}), b0 = torch::randn({5}), up = torch::randn({1, 5, (*o.stride())[0] == 2 ? 2 : 4, 48});
    auto run = [&](bool ours) {
      const torch::Tensor x = x0.clone().requires_grad_(), w = w0.clone().requires_grad_(), b = b0.clone().requires_grad_();
      auto with_bias = o;
      with_bias.bias(b);
      const torch::Tensor y = ours ? PrecisionConv2d(x, w, with_bias) : F::conv2d(x, w, with_bias);
      (y * up).sum().backward();
      return std::vector<torch::Tensor>{y.detach(), x.grad(), w.grad(), b.grad()};
    };
    const auto got = run(true), expected = run(false);
    EXPECT_TRUE(got[0].is_contiguous(at::MemoryFormat::ChannelsLast));
    for (size_t i = 0; i < got.size(); ++i) EXPECT_TRUE(torch::allclose(got[i], expected[i], 1e-5, 1e-5)) << i;
  }
}

TEST(ComputePrecision, AnFp32ScopeRunsItsConvolutionsInFp32UnderBf16) {
  SKIP_WITHOUT_BF16();
  torch::manual_seed(3);
  // Depths in metres: bf16 rounds them to 8 mantissa bits, fp32 does not.
  const torch::Tensor x = torch::rand({1, 16, 12, 16}) * 10, w = torch::randn({16, 16, 3, 3}), b = torch::randn({16});
  const auto o = F::Conv2dFuncOptions().padding(1).bias(b);
  const torch::Tensor exact = F::conv2d(x, w, o);
  ComputePrecisionGuard bf16(ComputePrecision::kBf16);
  EXPECT_FALSE(PrecisionConv2d(x, w, o).equal(exact)) << "bf16 did not run";
  {
    const Fp32Scope fp32;
    {
      const Fp32Scope nested;
    }
    EXPECT_TRUE(PrecisionConv2d(x, w, o).equal(exact)) << "the scope (after a nested one ended) must stay fp32";
  }
  EXPECT_FALSE(PrecisionConv2d(x, w, o).equal(exact)) << "bf16 again after the scope";
}

// Under bf16 a conv with too little work per element cast stays fp32 (a 1x1 32 -> 32 projection: 32 flop
// per element; a 1x1 32 -> 128 one: 51), one with enough runs bf16 (3x1 32 -> 32: 96).
TEST(ComputePrecision, ConvsTooSmallForTheirCastsStayFp32UnderBf16) {
  SKIP_WITHOUT_BF16();
  torch::manual_seed(7);
  const torch::Tensor x = torch::randn({1, 32, 16, 48});  // past ColumnsAsBatch's size
  ComputePrecisionGuard bf16(ComputePrecision::kBf16);
  for (const auto& shape : {std::vector<int64_t>{32, 32, 1, 1}, std::vector<int64_t>{128, 32, 1, 1}}) {
    const torch::Tensor w = torch::randn(shape);
    EXPECT_TRUE(PrecisionConv2d(x, w).equal(F::conv2d(x, w))) << shape[0];
  }
  const torch::Tensor w = torch::randn({32, 32, 3, 1});
  const auto o = F::Conv2dFuncOptions().padding({1, 0});
  EXPECT_FALSE(PrecisionConv2d(x, w, o).equal(F::conv2d(x, w, o)));
  EXPECT_LT(RelativeError(PrecisionConv2d(x, w, o), F::conv2d(x, w, o)), 3e-2);
}

TEST(ComputePrecision, Bf16ConvolutionsAreCloseInFp32OutWithFp32Gradients) {
  SKIP_WITHOUT_BF16();
  torch::manual_seed(2);
  const torch::Tensor x0 = torch::randn({1, 16, 20, 24}).contiguous(at::MemoryFormat::ChannelsLast);
  const torch::Tensor w0 = torch::randn({8, 16, 3, 3}) * 0.1, b0 = torch::randn({8});
  auto run = [&](ComputePrecision p) {
    ComputePrecisionGuard guard(p);
    const torch::Tensor x = x0.clone().requires_grad_(), w = w0.clone().requires_grad_(), b = b0.clone().requires_grad_();
    const torch::Tensor y = PrecisionConv2d(x, w, F::Conv2dFuncOptions().padding(1).bias(b));
    y.pow(2).sum().backward();
    return std::vector<torch::Tensor>{y.detach(), x.grad(), w.grad(), b.grad()};
  };
  const auto fp32 = run(ComputePrecision::kFp32), bf16 = run(ComputePrecision::kBf16);
  for (size_t i = 0; i < fp32.size(); ++i) {
    EXPECT_EQ(bf16[i].scalar_type(), torch::kFloat32) << i;
    EXPECT_LT(RelativeError(bf16[i], fp32[i]), 3e-2) << i;  // bf16 keeps 8 significant bits
    EXPECT_GT(RelativeError(bf16[i], fp32[i]), 0.0) << i;   // and really computed in bf16
  }
  EXPECT_TRUE(bf16[0].is_contiguous(at::MemoryFormat::ChannelsLast));
  // A conv module, and a 3D convolution.
  ComputePrecisionGuard guard(ComputePrecision::kBf16);
  torch::nn::Conv3d conv3(torch::nn::Conv3dOptions(4, 6, 3).padding(1));
  const torch::Tensor v = torch::randn({1, 4, 5, 6, 7});
  const torch::Tensor expected = conv3->forward(v);
  const torch::Tensor got = PrecisionConv(conv3, v);
  EXPECT_EQ(got.scalar_type(), torch::kFloat32);
  EXPECT_LT(RelativeError(got, expected), 3e-2);
}

// bf16 inference keeps the U-Net's activations bf16 from conv to conv: its output is bf16 (the fusion
// and the regression read it so), channels-last and within bf16 rounding of fp32 inference on the same
// weights; a bf16 input to PrecisionConv2d stays bf16. With gradients (training) nothing changes: the
// U-Net's activations stay fp32.
TEST(ComputePrecision, Bf16InferenceKeepsTheUNetInBf16) {
  SKIP_WITHOUT_BF16();
  torch::manual_seed(5);
  UNet3d unet(6, std::vector<int64_t>{8, 12}, 4);
  unet->eval();
  const torch::Tensor volume = torch::randn({1, 4, 6, 10, 14}), map = torch::randn({1, 2, 10, 14});
  torch::Tensor fp32, bf16;
  {
    torch::NoGradGuard no_grad;
    fp32 = unet->ForwardBlocks({volume, map});
    ComputePrecisionGuard guard(ComputePrecision::kBf16);
    EXPECT_TRUE(InferenceInBf16(volume));
    EXPECT_FALSE(InferenceInBf16(volume.to(torch::kBFloat16)));  // only fp32 activations are cast
    bf16 = unet->ForwardBlocks({volume, map});
    const torch::Tensor y = PrecisionConv2d(volume.flatten(1, 2).to(torch::kBFloat16), torch::randn({3, 24, 3, 3}),
                                            F::Conv2dFuncOptions().padding(1));
    EXPECT_EQ(y.scalar_type(), torch::kBFloat16);
  }
  EXPECT_EQ(fp32.scalar_type(), torch::kFloat32);
  EXPECT_EQ(bf16.scalar_type(), torch::kBFloat16);
  EXPECT_TRUE(bf16.is_contiguous(at::MemoryFormat::ChannelsLast3d));
  EXPECT_LT(RelativeError(bf16.to(torch::kFloat32), fp32), 5e-2);
  EXPECT_GT(RelativeError(bf16.to(torch::kFloat32), fp32), 0.0);
  ComputePrecisionGuard guard(ComputePrecision::kBf16);
  EXPECT_FALSE(InferenceInBf16(volume));  // gradients on
  {
    Fp32Scope fp32_scope;
    torch::NoGradGuard no_grad;
    EXPECT_FALSE(InferenceInBf16(volume));
  }
}

// The whole network at inference in bf16, three frames with the fused state carried: the state is bf16,
// the outputs float32, finite and close to fp32 on the same weights; a state from an fp32 step fuses
// into a bf16 step and back (a precision switched between frames).
TEST(ComputePrecision, ModelInferenceInBf16CarriesABf16StateAndStaysCloseToFp32) {
  SKIP_WITHOUT_BF16();
  torch::manual_seed(8);
  Config cfg = DefaultConfig();
  const DepthVideoModel model = BuildModel(cfg);
  // Open, as after training: closed (the initial value), the carried state would change no output.
  ASSERT_GT(testing::OpenFusionGates(*model), 0);
  model->eval();
  torch::NoGradGuard no_grad;
  // Small sideways moves: the alignment resamples the state.
  const std::vector<StepInput> frames = {RandomFrame(64, 96), RandomFrame(64, 96, 0.05), RandomFrame(64, 96, 0.1)};
  auto run = [&](ComputePrecision p) {
    ComputePrecisionGuard guard(p);
    FusionState state;
    std::vector<StepOutput> outs;
    for (const StepInput& in : frames) {
      outs.push_back(model->Step(in, state));
      state = outs.back().state;
    }
    return outs;
  };
  const std::vector<StepOutput> fp32 = run(ComputePrecision::kFp32), bf16 = run(ComputePrecision::kBf16);
  for (size_t i = 0; i < frames.size(); ++i) {
    EXPECT_EQ(fp32[i].state.volume.scalar_type(), torch::kFloat32);
    EXPECT_EQ(bf16[i].state.volume.scalar_type(), torch::kBFloat16);
    EXPECT_EQ(bf16[i].depth_m.scalar_type(), torch::kFloat32);
    EXPECT_EQ(bf16[i].confidence.scalar_type(), torch::kFloat32);
    EXPECT_TRUE(torch::isfinite(bf16[i].depth_m).all().item<bool>());
    const double mean_abs_diff = (bf16[i].depth_m - fp32[i].depth_m).abs().mean().item<double>();
    EXPECT_LT(mean_abs_diff, 0.02 * fp32[i].depth_m.abs().mean().item<double>()) << "frame " << i;
  }
  // The carried state matters in bf16: the last frame with it differs from the same frame alone by far more
  // than bf16's own error on it (cut the state and the two would be equal).
  {
    ComputePrecisionGuard guard(ComputePrecision::kBf16);
    const StepOutput alone = model->Step(frames[2], FusionState{});
    const double state_effect = (bf16[2].depth_m - alone.depth_m).abs().mean().item<double>();
    const double bf16_error = (bf16[2].depth_m - fp32[2].depth_m).abs().mean().item<double>();
    EXPECT_GT(state_effect, 3.0 * bf16_error) << "state effect " << state_effect << " m, bf16 error " << bf16_error << " m";
  }
  // An fp32 state into a bf16 step, and a bf16 state into an fp32 step.
  StepOutput mixed;
  {
    ComputePrecisionGuard guard(ComputePrecision::kBf16);
    mixed = model->Step(frames[1], fp32[0].state);
  }
  EXPECT_EQ(mixed.state.volume.scalar_type(), torch::kBFloat16);
  EXPECT_LT((mixed.depth_m - bf16[1].depth_m).abs().mean().item<double>(), 0.02 * bf16[1].depth_m.abs().mean().item<double>());
  const StepOutput back = model->Step(frames[2], mixed.state);
  EXPECT_EQ(back.state.volume.scalar_type(), torch::kFloat32);
  EXPECT_TRUE(torch::isfinite(back.depth_m).all().item<bool>());
}

// The whole network in bf16: a training step forward and backward stays finite and close to fp32 on the
// same weights and inputs (the accuracy cost after training is measured in the README).
TEST(ComputePrecision, ModelTrainingStepInBf16IsFiniteAndCloseToFp32) {
  SKIP_WITHOUT_BF16();
  torch::manual_seed(3);  // before the model: its initial weights decide how far bf16 moves the gradients
  Config cfg = DefaultConfig();
  const DepthVideoModel model = BuildModel(cfg);
  model->train();
  const StepInput in = RandomFrame(48, 64);
  auto run = [&](ComputePrecision p) {
    ComputePrecisionGuard guard(p);
    model->zero_grad();
    FusionState state;
    StepOutput first = model->Step(in, state);
    StepOutput second = model->Step(in, first.state);  // through the fusion with a previous frame
    (first.depth_m.mean() + second.depth_m.mean() + second.coarse_depth_m.mean()).backward();
    double grad_norm = 0.0;
    bool finite = true;
    for (const auto& p : model->parameters())
      if (p.grad().defined()) {
        finite = finite && torch::isfinite(p.grad()).all().item<bool>();
        grad_norm += p.grad().pow(2).sum().item<double>();
      }
    return std::make_tuple(second.depth_m.detach(), second.coarse_depth_m.detach(), std::sqrt(grad_norm), finite);
  };
  // BatchNorm in training mode: both runs see the same batch statistics; running stats do not matter here.
  const auto [depth32, coarse32, grad32, finite32] = run(ComputePrecision::kFp32);
  const auto [depth16, coarse16, grad16, finite16] = run(ComputePrecision::kBf16);
  EXPECT_TRUE(finite32);
  EXPECT_TRUE(finite16);
  EXPECT_TRUE(torch::isfinite(depth16).all().item<bool>());
  EXPECT_EQ(depth16.scalar_type(), torch::kFloat32);
  EXPECT_LT((depth16 - depth32).abs().mean().item<double>(), 0.02 * depth32.abs().mean().item<double>())
      << "mean depth " << depth32.abs().mean().item<double>();
  EXPECT_LT((coarse16 - coarse32).abs().mean().item<double>(), 0.02 * coarse32.abs().mean().item<double>())
      << "mean coarse depth " << coarse32.abs().mean().item<double>();
  EXPECT_NEAR(grad16 / grad32, 1.0, 0.1) << "gradient norms " << grad16 << " (bf16), " << grad32 << " (fp32)";
}

TEST(ComputePrecision, BuildModelAppliesSystemPrecision) {
  SKIP_WITHOUT_BF16();
  ComputePrecisionGuard restore(ComputePrecision::kFp32);
  Config cfg = DefaultConfig();
  cfg.Set("system.precision", std::string("bf16"));
  (void)BuildModel(cfg);
  EXPECT_EQ(GetComputePrecision(), ComputePrecision::kBf16);
}

}  // namespace
}  // namespace rayfusion
