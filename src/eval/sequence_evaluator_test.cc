#include "eval/sequence_evaluator.h"

#include <gtest/gtest.h>

#include "core/config.h"
#include "core/testing.h"
#include "data/pipeline_test_dataset.h"
#include "data/sparse_sampler.h"
#include "models/model_registry.h"

namespace rayfusion {
namespace {

TEST(SequenceEvaluator, CoarseOutputScoresTheRegressionBeforeRefinement) {
  testing::TempDir dir;
  GenerateSyntheticDataset(testing::TinySyntheticOptions(0, 0, 1, 3), dir / "data");
  const auto dataset = testing::OpenGenerated(dir / "data", Split::kTest);
  Config cfg = Config::Defaults();
  torch::manual_seed(0);
  const DepthVideoModel model = BuildModel(cfg);  // untrained: NLSPN starts as identity plus the sparse reset
  const SparseSampler sampler(SparseSamplerOptions::FromConfig(cfg, true));
  EvaluationOptions options = EvaluationOptions::FromConfig(cfg);
  const EvaluationResult refined = EvaluateModel(*model, *dataset, sampler, options);
  options.coarse_output = true;
  const EvaluationResult coarse = EvaluateModel(*model, *dataset, sampler, options);
  EXPECT_EQ(refined.method, "rayfusion");
  EXPECT_EQ(coarse.method, "rayfusion coarse");
  ASSERT_EQ(coarse.frames, 3);
  // The refinement re-imposes the exact sparse samples: on the same frames it can only be closer to the GT.
  EXPECT_LT(refined.mean.mae, coarse.mean.mae);
  cfg.Set("eval.output", std::string("coarse"));
  EXPECT_TRUE(EvaluationOptions::FromConfig(cfg).coarse_output);
}

}  // namespace
}  // namespace rayfusion
