#include "eval/inference_run.h"

#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>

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

TEST(InferenceRun, WritesDepthPngsColourAndErrorMapsAndASummaryWithTheMetricsAgainstGt) {
  testing::TempDir dir;
  GenerateSyntheticDataset(testing::TinySyntheticOptions(0, 0, 2, 2), dir / "data");
  const Config cfg = LoadConfig((testing::SourceDir() / "configs" / "synthetic.yaml").string(),
                                  {"data.root=" + (dir / "data").string(), "data.sparse.num_points=40",
                                   "model.spn.iterations=2"});
  torch::manual_seed(0);
  DepthVideoModel model = BuildModel(cfg);
  InferenceRunOptions options;
  options.output_dir = (dir / "out").string();
  const nlohmann::json summary = RunInference(cfg, *model, options);
  EXPECT_EQ(summary["frames"].get<int64_t>(), 4);
  EXPECT_EQ(summary["metrics_against_gt"]["frames"].get<int64_t>(), 4);
  EXPECT_FALSE(summary.contains("video"));
  EXPECT_EQ(nlohmann::json::parse(ReadTextFile(dir / "out" / "summary.json")), summary);
  // Several sequences: the stem carries the sequence id.
  const cv::Mat depth = cv::imread((dir / "out" / "depth" / "synth_test_001_1.png").string(), cv::IMREAD_UNCHANGED);
  ASSERT_EQ(depth.type(), CV_16U);
  EXPECT_EQ(depth.size(), cv::Size(48, 32));
  EXPECT_TRUE(fs::exists(dir / "out" / "color" / "synth_test_000_0.png"));
  EXPECT_TRUE(fs::exists(dir / "out" / "error" / "synth_test_000_0.png")) << "the frames have GT";
  EXPECT_FALSE(fs::exists(dir / "out" / "ply")) << "infer.write_ply is off";
  EXPECT_TRUE(fs::exists(dir / "out" / "config.yaml"));
}

}  // namespace
}  // namespace rayfusion
