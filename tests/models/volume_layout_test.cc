#include "models/volume_layout.h"

#include <gtest/gtest.h>

#include "core/error.h"
#include "models/pseudo3d_conv.h"
#include "models/unet3d.h"

namespace rayfusion {
namespace {

namespace F = torch::nn::functional;

float MaxDiff(const torch::Tensor& a, const torch::Tensor& b) { return (a - b).abs().max().item<float>(); }

bool IsChannelsLast3d(const torch::Tensor& t) { return t.is_contiguous(at::MemoryFormat::ChannelsLast3d); }

TEST(VolumeLayout, ViewsAreZeroCopyAndRoundTrip) {
  const torch::Tensor v = ToChannelsLast3d(torch::randn({2, 5, 3, 4, 6}));
  EXPECT_TRUE(IsChannelsLast3d(v));
  const torch::Tensor planes = PlaneView(v), rays = RayView(v), tokens = TokenView(v);
  for (const torch::Tensor* view : {&planes, &rays, &tokens}) EXPECT_EQ(view->data_ptr(), v.data_ptr());
  EXPECT_EQ(planes.sizes(), (std::vector<int64_t>{6, 5, 4, 6}));
  EXPECT_EQ(rays.sizes(), (std::vector<int64_t>{2, 5, 3, 24}));
  EXPECT_EQ(tokens.sizes(), (std::vector<int64_t>{2, 3, 24, 5}));
  // Plane d of batch b is v[b, :, d]; token (b, d, y w + x) is v[b, :, d, y, x].
  EXPECT_TRUE(planes[1 * 3 + 2].equal(v.index({1, torch::indexing::Slice(), 2})));
  EXPECT_TRUE(tokens.index({1, 2, 3 * 6 + 4}).equal(v.index({1, torch::indexing::Slice(), 2, 3, 4})));
  EXPECT_TRUE(FromPlaneView(planes, 2).equal(v));
  EXPECT_TRUE(FromRayView(rays, 4, 6).equal(v));
  EXPECT_TRUE(FromTokenView(tokens, 4, 6).equal(v));
  EXPECT_TRUE(IsChannelsLast3d(FromTokenView(tokens, 4, 6)));
  EXPECT_THROW(PlaneView(torch::randn({2, 3, 4})), Error);
}

// For a batch of one too, the 2D views look channels-last to LibTorch (suggest_memory_format checks every
// stride, the size-1 batch's included): a conv would otherwise copy its input to NCHW first.
TEST(VolumeLayout, ViewsOfABatchOfOneSuggestChannelsLast) {
  const torch::Tensor v = ToChannelsLast3d(torch::randn({1, 5, 3, 4, 6}));
  const torch::Tensor planes = PlaneView(v);
  for (const torch::Tensor& view : {planes, RayView(v), RayView(FromPlaneView(planes, 1)), RayView(FromPlaneView(planes.clone(), 1))}) {
    EXPECT_EQ(view.suggest_memory_format(), at::MemoryFormat::ChannelsLast) << view.sizes() << " " << view.strides();
  }
  EXPECT_TRUE(IsChannelsLast3d(FromRayView(RayView(v), 4, 6)));
}

TEST(VolumeLayout, UpsampleCatAndPointwiseConvMatchTheNcdhwOps) {
  torch::manual_seed(1);
  for (const auto& size : {std::vector<int64_t>{2, 3, 8, 6, 10}, std::vector<int64_t>{1, 4, 5, 7, 9}}) {
    const torch::Tensor x = torch::randn(size);
    const std::vector<int64_t> up_size = {size[2] + 3, size[3] * 2 - 1, size[4] + 1};
    const torch::Tensor up = UpsampleNearestVolume(ToChannelsLast3d(x), up_size);
    EXPECT_TRUE(up.equal(F::interpolate(x, F::InterpolateFuncOptions().size(up_size).mode(torch::kNearest))));
    EXPECT_TRUE(IsChannelsLast3d(up));
    const torch::Tensor y = torch::randn({size[0], 2, size[2], size[3], size[4]});
    const torch::Tensor cat = CatChannels({ToChannelsLast3d(x), y});
    EXPECT_TRUE(cat.equal(torch::cat({x, y}, 1)));
    EXPECT_TRUE(IsChannelsLast3d(cat));
    const torch::Tensor w = torch::randn({7, size[1], 1, 1, 1}), b = torch::randn({7});
    EXPECT_LT(MaxDiff(PointwiseConv3d(ToChannelsLast3d(x), w, b), F::conv3d(x, w, F::Conv3dFuncOptions().bias(b))), 1e-5);
  }
}

// The Conv3d + BatchNorm3d + ELU block Pseudo3dConv replaces, on the same weights.
torch::Tensor ReferencePseudo3d(torch::nn::Module& m, const torch::Tensor& x, bool training) {
  auto p = m.named_parameters();
  auto buf = m.named_buffers();
  auto bn = [&](const torch::Tensor& y, const std::string& name) {
    return F::batch_norm(y, buf[name + ".running_mean"].clone(), buf[name + ".running_var"].clone(),
                         F::BatchNormFuncOptions().weight(p[name + ".weight"]).bias(p[name + ".bias"]).training(training));
  };
  const torch::Tensor y = F::elu(bn(F::conv3d(x, p["conv1.weight"], F::Conv3dFuncOptions().padding({0, 1, 1})), "bn1"));
  return F::elu(bn(F::conv3d(y, p["conv2.weight"], F::Conv3dFuncOptions().padding({1, 0, 0})), "bn2"));
}

TEST(Pseudo3dConv, EqualsConv3dWithBatchNorm3dInTrainingAndEvaluation) {
  torch::manual_seed(2);
  Pseudo3dConv conv(5, 6);
  const torch::Tensor x = torch::randn({2, 5, 4, 7, 9});
  for (bool training : {true, false}) {
    conv->train(training);
    const torch::Tensor expected = ReferencePseudo3d(*conv, x, training);
    const torch::Tensor got = conv->forward(x);
    EXPECT_TRUE(IsChannelsLast3d(got));
    EXPECT_LT(MaxDiff(got, expected), 1e-4) << (training ? "training" : "eval");
  }
  {
    torch::InferenceMode guard;  // evaluation without gradients: the batch norms are folded into the convs
    EXPECT_LT(MaxDiff(conv->forward(x), ReferencePseudo3d(*conv, x, false)), 1e-4);
  }
  // Gradients reach the Conv3d weights through the 2D views.
  conv->train();
  conv->forward(x).sum().backward();
  for (const auto& p : conv->parameters()) {
    ASSERT_TRUE(p.grad().defined());
    EXPECT_GT(p.grad().abs().sum().item<float>(), 0.0f);
  }
}

// A plane-invariant block (the cost volume's image features) gives what its broadcast volume gives:
// output and gradients, in training, evaluation and inference; blocks interleaved in channel order.
TEST(Pseudo3dConv, PlaneInvariantBlocksEqualTheirBroadcastVolume) {
  torch::manual_seed(3);
  Pseudo3dConv conv(6, 5);
  const int64_t B = 2, D = 4, h = 7, w = 9;
  const torch::Tensor a = torch::randn({B, 3, D, h, w}), map = torch::randn({B, 2, h, w}),
                      c = torch::randn({B, 1, D, h, w});
  const auto full = [&](const torch::Tensor& m) {
    return CatChannels({a, m.unsqueeze(2).expand({B, 2, D, h, w}), c}).contiguous(at::MemoryFormat::ChannelsLast3d);
  };
  for (bool training : {true, false}) {
    conv->train(training);
    const torch::Tensor m1 = map.clone().requires_grad_(), m2 = map.clone().requires_grad_();
    const torch::Tensor expected = conv->forward(full(m1));
    const torch::Tensor got = conv->ForwardBlocks({a, m2, c});
    EXPECT_TRUE(IsChannelsLast3d(got));
    EXPECT_LT(MaxDiff(got, expected), 1e-4) << (training ? "training" : "eval");
    const torch::Tensor g = torch::randn_like(expected);
    const torch::Tensor w1 = conv->named_parameters()["conv1.weight"];
    const auto expected_grads = torch::autograd::grad({expected}, {m1, w1}, {g});
    const auto got_grads = torch::autograd::grad({got}, {m2, w1}, {g});
    EXPECT_LT(MaxDiff(got_grads[0], expected_grads[0]), 1e-3) << "map gradient";
    EXPECT_LT(MaxDiff(got_grads[1], expected_grads[1]), 1e-3) << "weight gradient";
  }
  {
    torch::InferenceMode guard;  // the batch norm folded into both convs
    EXPECT_LT(MaxDiff(conv->ForwardBlocks({a, map, c}), conv->forward(full(map))), 1e-4);
  }
  EXPECT_THROW(conv->ForwardBlocks({a, map}), Error);  // 5 channels for a conv of 6
  EXPECT_THROW(conv->ForwardBlocks({map, torch::randn({B, 4, h, w})}), Error);  // nothing varies along the planes
  EXPECT_THROW(conv->ForwardBlocks({a, torch::randn({B, 2, h + 1, w}), c}), Error);  // the map's size
}

TEST(UNet3d, PlaneInvariantBlocksEqualTheirBroadcastVolume) {
  torch::manual_seed(4);
  UNet3d unet(5, std::vector<int64_t>{4, 6}, 3);
  const int64_t B = 1, D = 4, h = 6, w = 10;
  const torch::Tensor volume = torch::randn({B, 3, D, h, w}), map = torch::randn({B, 2, h, w});
  const torch::Tensor full = CatChannels({volume, map.unsqueeze(2).expand({B, 2, D, h, w})});
  for (bool training : {true, false}) {
    unet->train(training);
    EXPECT_LT(MaxDiff(unet->ForwardBlocks({volume, map}), unet->forward(full)), 1e-4) << training;
  }
}

}  // namespace
}  // namespace rayfusion
