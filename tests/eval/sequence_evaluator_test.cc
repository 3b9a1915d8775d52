#include "eval/sequence_evaluator.h"

#include <gtest/gtest.h>

#include "config/config_tree.h"
#include "core/config.h"
#include "core/option_binder.h"
#include "data/sparse_sampler.h"
#include "models/model_registry.h"
#include "support/fusion_gate_test_util.h"
#include "support/pipeline_test_dataset.h"
#include "support/testing.h"

namespace rayfusion {
namespace {

// An untrained default model (NLSPN starts as identity plus the sparse reset; the fusion gate opened, as a
// few training steps would, so that fused frames differ from single-view ones) on a generated test sequence.
struct EvaluationSetup {
  explicit EvaluationSetup(int64_t frames) {
    GenerateSyntheticDataset(testing::TinySyntheticOptions(0, 0, 1, frames), dir / "data");
    dataset = testing::OpenGenerated(dir / "data", Split::kTest);
    torch::manual_seed(0);
    model = BuildModel(cfg);
    testing::OpenFusionGates(*model);
  }
  EvaluationResult Run(const EvaluationOptions& options) const {
    return EvaluateModel(*model, *dataset, sampler, options);
  }
  testing::TempDir dir;
  Config cfg = DefaultConfig();
  std::unique_ptr<SequenceDataset> dataset;
  DepthVideoModel model{nullptr};
  SparseSampler sampler{SparseSamplerOptions::FromConfig(cfg, true)};
};

// The model's input shares the batch's tensors (no copy); the batch's GT and ids stay out of it.
TEST(SequenceEvaluator, StepInputSharesTheBatchTensors) {
  FrameBatch batch;
  batch.rgb = torch::rand({2, 3, 8, 10});
  batch.sparse_depth_m = torch::rand({2, 1, 8, 10});
  batch.gt_depth_m = torch::rand({2, 1, 8, 10});
  batch.K = torch::eye(3).repeat({2, 1, 1});
  batch.cam_to_world = torch::eye(4).repeat({2, 1, 1});
  const StepInput input = ToStepInput(batch);
  EXPECT_TRUE(input.rgb.is_same(batch.rgb));
  EXPECT_TRUE(input.sparse_depth_m.is_same(batch.sparse_depth_m));
  EXPECT_TRUE(input.cam_to_world.is_same(batch.cam_to_world));
  EXPECT_TRUE(input.K.is_same(batch.K));
}

TEST(SequenceEvaluator, CoarseOutputScoresTheRegressionBeforeRefinement) {
  EvaluationSetup s(3);
  EvaluationOptions options = ReadOptions<EvaluationOptions>(s.cfg);
  const EvaluationResult refined = s.Run(options);
  options.coarse_output = true;
  const EvaluationResult coarse = s.Run(options);
  EXPECT_EQ(refined.method, "rayfusion");
  EXPECT_EQ(coarse.method, "rayfusion coarse");
  ASSERT_EQ(coarse.frames, 3);
  // The refinement re-imposes the exact sparse samples: on the same frames it can only be closer to the GT.
  EXPECT_LT(refined.mean.mae, coarse.mean.mae);
  s.cfg.Set("eval.output", std::string("coarse"));
  EXPECT_TRUE(ReadOptions<EvaluationOptions>(s.cfg).coarse_output);
}

TEST(SequenceEvaluator, StateResetEveryNFramesRunsThoseFramesSingleView) {
  EvaluationSetup s(7);
  EvaluationOptions options = ReadOptions<EvaluationOptions>(s.cfg);
  const EvaluationResult recurrent = s.Run(options);
  options.single_view = true;
  const EvaluationResult single = s.Run(options);
  options.single_view = false;
  options.state_reset_every = 3;
  const EvaluationResult reset = s.Run(options);
  EXPECT_EQ(reset.method, "rayfusion (state reset every 3)");
  ASSERT_EQ(reset.per_frame.size(), 7u);
  for (size_t i = 0; i < 7; ++i) {
    const bool restarts = i % 3 == 0;
    EXPECT_EQ(reset.per_frame[i].fused, !restarts) << "frame " << i;
    // A restarted frame is exactly the single-view one; frame 1 has the same one-frame state either way.
    if (restarts) {
      EXPECT_DOUBLE_EQ(reset.per_frame[i].metrics.mae, single.per_frame[i].metrics.mae) << i;
    }
    if (i == 1) {
      EXPECT_DOUBLE_EQ(reset.per_frame[i].metrics.mae, recurrent.per_frame[i].metrics.mae);
    }
  }
  EXPECT_NE(reset.per_frame[3].metrics.mae, recurrent.per_frame[3].metrics.mae) << "frame 3 lost its state";
  s.cfg.Set("eval.state_reset_every", int64_t{5});
  EXPECT_EQ(ReadOptions<EvaluationOptions>(s.cfg).state_reset_every, 5);
}

// Nearest fill of the samples a model with model.sample_accumulation.* sees: the previous frames' samples,
// reprojected with the poses, join each frame's own, so that on a static generated scene the fill gains.
TEST(SequenceEvaluator, BaselineWithSampleAccumulationFillsFromThePreviousFramesSamples) {
  EvaluationSetup s(6);
  s.cfg.MergeOverrides({"data.eval_sparse.policy=random_points", "data.eval_sparse.num_points=20"});
  const SparseSampler sampler(SparseSamplerOptions::FromConfig(s.cfg, true));
  const EvaluationOptions options = ReadOptions<EvaluationOptions>(s.cfg);
  const EvaluationResult plain = EvaluateBaseline("nearest", *s.dataset, sampler, options, 10.0);
  Config accumulating = s.cfg;
  accumulating.MergeOverrides({"model.sample_accumulation.max_age_frames=5"});
  const EvaluationResult accumulated = EvaluateBaseline("nearest", *s.dataset, sampler, options, 10.0, nullptr,
                                                        ReadOptions<SampleAccumulationOptions>(accumulating));
  ASSERT_EQ(accumulated.per_frame.size(), 6u);
  EXPECT_EQ(accumulated.per_frame[0].sparse_points, 20);
  EXPECT_DOUBLE_EQ(accumulated.per_frame[0].metrics.mae, plain.per_frame[0].metrics.mae) << "nothing to carry yet";
  for (size_t i = 1; i < 6; ++i)
    EXPECT_LT(accumulated.per_frame[i].metrics.mae, plain.per_frame[i].metrics.mae) << "frame " << i;
  EXPECT_LT(accumulated.mean.mae, 0.9 * plain.mean.mae);
}

}  // namespace
}  // namespace rayfusion
