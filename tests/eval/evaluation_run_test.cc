#include "eval/evaluation_run.h"

#include <gtest/gtest.h>

#include "config/config_tree.h"
#include "core/config.h"
#include "core/error.h"
#include "core/file_util.h"
#include "models/model_registry.h"
#include "support/pipeline_test_dataset.h"
#include "support/testing.h"

namespace rayfusion {
namespace {

namespace fs = std::filesystem;

// Two generated test sequences of three 48 x 32 frames, read with the synthetic recipe.
struct EvalFolderSetup {
  EvalFolderSetup() { GenerateSyntheticDataset(testing::TinySyntheticOptions(0, 0, 2, 3), dir / "data"); }
  Config MakeConfig(const std::vector<std::string>& more = {}) const {
    std::vector<std::string> overrides = {"data.root=" + (dir / "data").string(), "data.sparse.num_points=40",
                                          "model.spn.iterations=2"};
    overrides.insert(overrides.end(), more.begin(), more.end());
    return LoadConfig((testing::SourceDir() / "configs" / "synthetic.yaml").string(), overrides);
  }
  testing::TempDir dir;
};

TEST(EvaluationRun, ABaselineWritesTheRecordPerFrameRowsConfigAndTheMapsOfTheFirstFrames) {
  EvalFolderSetup s;
  EvaluationRunOptions options;
  options.output_dir = (s.dir / "nearest").string();
  options.baseline = "nearest";
  options.save_images = 2;
  const MetricsRecord record = RunEvaluation(s.MakeConfig(), options);
  EXPECT_EQ(record.method, "nearest");
  EXPECT_EQ(record.frames, 6);
  EXPECT_EQ(record.distance_unit, "m");
  EXPECT_GT(record.depth.mae, 0.0);
  EXPECT_FALSE(record.reconstruction.has_value());
  // metrics.json holds what was returned; per_frame.csv one row per frame.
  const fs::path out = s.dir / "nearest";
  EXPECT_EQ(MetricsRecordToJson(ReadMetricsRecord(out / "metrics.json"), MetricsLayout::kEvaluation),
            MetricsRecordToJson(record, MetricsLayout::kEvaluation));
  const std::vector<FrameResult> rows = ReadPerFrameCsv(out / "per_frame.csv");
  ASSERT_EQ(rows.size(), 6u);
  EXPECT_EQ(rows[3].sequence_id, "synth_test_001");
  EXPECT_TRUE(fs::exists(out / "config.yaml"));
  EXPECT_TRUE(fs::exists(out / "images" / "synth_test_000_1_depth.npy"));
  EXPECT_FALSE(fs::exists(out / "images" / "synth_test_000_2_depth.npy")) << "two frames only";
  EXPECT_FALSE(fs::exists(out / "images" / "synth_test_000_0_confidence.npy")) << "a baseline has no confidence";
}

TEST(EvaluationRun, DistanceBandsArePooledOverTheirPixelsAndSplitTheScoredOnes) {
  EvalFolderSetup s;
  EvaluationRunOptions options;
  options.output_dir = (s.dir / "bands").string();
  options.baseline = "nearest";
  const MetricsRecord record = RunEvaluation(s.MakeConfig({"eval.distance_bands_m=[0, 2.5, 100]"}), options);
  ASSERT_EQ(record.bands.size(), 2u);
  EXPECT_DOUBLE_EQ(record.bands[0].min_m, 0.0);
  EXPECT_DOUBLE_EQ(record.bands[1].max_m, 100.0);
  // The bands split the scored pixels, and pooled over pixels their MAEs give the pixel-weighted MAE of the
  // frames (per_frame.csv: each frame's MAE and pixels).
  const std::vector<FrameResult> rows = ReadPerFrameCsv(fs::path(options.output_dir) / "per_frame.csv");
  int64_t pixels = 0;
  double weighted_mae = 0;
  for (const FrameResult& f : rows) {
    pixels += f.metrics.valid_pixels;
    weighted_mae += f.metrics.mae * f.metrics.valid_pixels;
  }
  const auto& near = record.bands[0].mean;
  const auto& far = record.bands[1].mean;
  ASSERT_GT(near.valid_pixels, 0);
  ASSERT_GT(far.valid_pixels, 0);
  EXPECT_EQ(near.valid_pixels + far.valid_pixels, pixels);
  EXPECT_NEAR((near.mae * near.valid_pixels + far.mae * far.valid_pixels) / pixels, weighted_mae / pixels, 1e-4);
  EXPECT_NE(near.mae, far.mae);
}

TEST(EvaluationRun, AModelIsLoadedOnceTheDataAreFoundAndItsConfidenceIsMapped) {
  EvalFolderSetup s;
  int loads = 0;
  EvaluationRunOptions options;
  options.output_dir = (s.dir / "model").string();
  options.save_images = 1;
  options.load_model = [&loads](const Config& cfg) {
    ++loads;
    torch::manual_seed(0);
    return BuildModel(cfg);
  };
  // A split without scenes fails before the model is loaded.
  EvaluationRunOptions empty = options;
  empty.split = "val";
  EXPECT_FALSE(testing::ErrorMessageOf([&] { RunEvaluation(s.MakeConfig(), empty); }).empty());
  EXPECT_EQ(loads, 0);

  const MetricsRecord record = RunEvaluation(s.MakeConfig({"eval.single_view=true"}), options);
  EXPECT_EQ(loads, 1);
  EXPECT_EQ(record.method, "rayfusion (single-view)");
  EXPECT_EQ(record.frames, 6);
  EXPECT_TRUE(fs::exists(s.dir / "model" / "images" / "synth_test_000_0_confidence.npy"));
}

TEST(EvaluationRun, ReconstructionWithoutOpen3DIsRefusedBeforeAnythingIsWritten) {
  if (Open3DAvailable()) GTEST_SKIP() << "this build has Open3D (cli_eval_command_test scores a reconstruction)";
  EvalFolderSetup s;
  EvaluationRunOptions options;
  options.output_dir = (s.dir / "rec").string();
  options.baseline = "nearest";
  const std::string err =
      testing::ErrorMessageOf([&] { RunEvaluation(s.MakeConfig({"eval.reconstruction.enabled=true"}), options); });
  EXPECT_NE(err.find("eval.reconstruction.enabled"), std::string::npos) << err;
  EXPECT_FALSE(fs::exists(s.dir / "rec"));
}

}  // namespace
}  // namespace rayfusion
