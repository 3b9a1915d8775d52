#include "data/batch.h"

#include "core/error.h"
#include "data/synthetic_generator.h"
#include "support/testing.h"

namespace rayfusion {
namespace {

Frame MakeFrame(const std::string& sequence, int64_t index, int width, int height, bool with_gt = true) {
  SyntheticOptions options;
  options.width_px = width;
  options.height_px = height;
  options.frames_per_sequence = 3;
  const SyntheticScene scene = MakeSyntheticScene(options, Split::kTrain, index);
  Frame f;
  f.sequence_id = sequence;
  f.frame_id = std::to_string(index);
  f.index = index;
  f.K = SyntheticIntrinsics(options);
  f.cam_to_world = scene.cam_to_world[1];
  RenderSyntheticFrame(scene, f.K, f.cam_to_world, width, height, &f.rgb, &f.gt_depth_m);
  f.sparse_depth_m = cv::Mat::zeros(height, width, CV_32F);
  f.sparse_depth_m.at<float>(3, 4) = 1.25f;
  if (!with_gt) f.gt_depth_m.release();
  return f;
}

TEST(FrameBatch, ShapesTypesAndValues) {
  std::vector<Frame> frames = {MakeFrame("a", 0, 40, 30), MakeFrame("b", 1, 40, 30)};
  frames[1].has_pose = false;
  const FrameBatch batch = MakeFrameBatch(frames);
  EXPECT_EQ(batch.size(), 2);
  EXPECT_EQ(batch.rgb.sizes(), torch::IntArrayRef({2, 3, 30, 40}));
  EXPECT_EQ(batch.sparse_depth_m.sizes(), torch::IntArrayRef({2, 1, 30, 40}));
  EXPECT_EQ(batch.gt_depth_m.sizes(), torch::IntArrayRef({2, 1, 30, 40}));
  EXPECT_EQ(batch.K.sizes(), torch::IntArrayRef({2, 3, 3}));
  EXPECT_EQ(batch.cam_to_world.sizes(), torch::IntArrayRef({2, 4, 4}));
  EXPECT_EQ(batch.pose_valid.sizes(), torch::IntArrayRef({2}));
  EXPECT_EQ(batch.rgb.scalar_type(), torch::kFloat32);
  EXPECT_EQ(batch.pose_valid.scalar_type(), torch::kBool);
  EXPECT_TRUE(batch.pose_valid[0].item<bool>());
  EXPECT_FALSE(batch.pose_valid[1].item<bool>());
  EXPECT_GE(batch.rgb.min().item<float>(), 0.0f);
  EXPECT_LE(batch.rgb.max().item<float>(), 1.0f);
  // Channel order RGB and layout CHW: pixel (u=7, v=5) of frame 1.
  const cv::Vec3b px = frames[1].rgb.at<cv::Vec3b>(5, 7);
  for (int c = 0; c < 3; ++c) EXPECT_FLOAT_EQ(batch.rgb[1][c][5][7].item<float>(), px[c] / 255.0f);
  EXPECT_FLOAT_EQ(batch.sparse_depth_m[0][0][3][4].item<float>(), 1.25f);
  EXPECT_FLOAT_EQ(batch.gt_depth_m[1][0][20][30].item<float>(), frames[1].gt_depth_m.at<float>(20, 30));
  EXPECT_FLOAT_EQ(batch.K[0][0][2].item<float>(), static_cast<float>(frames[0].K.cx_px));
  EXPECT_FLOAT_EQ(batch.cam_to_world[1][0][3].item<float>(), static_cast<float>(frames[1].cam_to_world.t()[0]));
  EXPECT_EQ(batch.sequence_ids, (std::vector<std::string>{"a", "b"}));
  EXPECT_EQ(batch.frame_indices, (std::vector<int64_t>{0, 1}));

}

TEST(FrameBatch, DifferentSizesAreAnErrorNamingBothFrames) {
  try {
    MakeFrameBatch({MakeFrame("seq_small", 0, 40, 30), MakeFrame("seq_large", 1, 48, 30)});
    FAIL() << "different sizes must not batch";
  } catch (const Error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("seq_small"), std::string::npos) << what;
    EXPECT_NE(what.find("seq_large"), std::string::npos) << what;
    EXPECT_NE(what.find("48x30"), std::string::npos) << what;
  }
  Frame bad = MakeFrame("bad_sparse", 0, 40, 30);
  bad.sparse_depth_m = cv::Mat::zeros(30, 40, CV_16U);
  EXPECT_THROW(MakeFrameBatch({bad}), Error);
}

TEST(FrameBatch, GroundTruthOptional) {
  EXPECT_FALSE(MakeFrameBatch({MakeFrame("a", 0, 20, 16, false)}).gt_depth_m.defined());
  const FrameBatch mixed = MakeFrameBatch({MakeFrame("a", 0, 20, 16, false), MakeFrame("b", 1, 20, 16, true)});
  ASSERT_TRUE(mixed.gt_depth_m.defined());
  EXPECT_EQ(mixed.gt_depth_m[0].abs().sum().item<float>(), 0.0f) << "a frame without GT is all invalid";
  EXPECT_GT(mixed.gt_depth_m[1].min().item<float>(), 0.0f);
}

TEST(ClipBatch, TimeMajor) {
  std::vector<std::vector<Frame>> clips = {{MakeFrame("a", 0, 20, 16), MakeFrame("a", 1, 20, 16)},
                                           {MakeFrame("b", 2, 20, 16), MakeFrame("b", 0, 20, 16)},
                                           {MakeFrame("c", 1, 20, 16), MakeFrame("c", 2, 20, 16)}};
  const ClipBatch batch = MakeClipBatch(clips);
  ASSERT_EQ(batch.size(), 2u);
  EXPECT_EQ(batch[0].size(), 3);
  EXPECT_EQ(batch[1].sequence_ids, (std::vector<std::string>{"a", "b", "c"}));
  EXPECT_EQ(batch[1].frame_indices, (std::vector<int64_t>{1, 0, 2}));
  clips[1].pop_back();
  EXPECT_THROW(MakeClipBatch(clips), Error);
}

}  // namespace
}  // namespace rayfusion
