#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "core/file_util.h"
#include "data/synthetic_generator.h"
#include "eval/metrics_record.h"
#include "eval/report.h"
#include "eval/tsdf_reconstruction.h"
#include "support/cli_testing.h"
#include "support/pipeline_test_dataset.h"
#include "support/testing.h"

namespace rayfusion {
namespace {

namespace fs = std::filesystem;
using testing::RunRayfusion;

TEST(EvalCommand, BaselineWritesMetricsAndPerFrameRowsAndReportGathersThem) {
  testing::TempDir dir;
  SyntheticOptions o = testing::TinySyntheticOptions(0, 0, 2, 3);
  GenerateSyntheticDataset(o, dir / "data");
  const std::vector<std::string> common = {"--config", (testing::SourceDir() / "configs" / "synthetic.yaml").string(),
                                           "data.root=" + (dir / "data").string(), "data.sparse.num_points=40",
                                           "system.log_level=warn"};
  for (const char* baseline : {"nearest", "ip_basic"}) {
    std::vector<std::string> args = {"eval", "--baseline", baseline, "--output", (dir / baseline).string(), "--save-images", "1"};
    args.insert(args.end(), common.begin(), common.end());
    const auto r = RunRayfusion(args);
    ASSERT_EQ(r.code, 0) << r.err;
    // metrics.json is the metrics record, in its one layout (eval/metrics_record_test.cc: that of older builds).
    const fs::path metrics_path = dir / baseline / "metrics.json";
    const MetricsRecord metrics = ReadMetricsRecord(metrics_path);
    EXPECT_EQ(MetricsRecordToJson(metrics, MetricsLayout::kEvaluation), nlohmann::json::parse(ReadTextFile(metrics_path)));
    EXPECT_EQ(metrics.method, baseline);
    EXPECT_EQ(metrics.frames, 6);
    EXPECT_EQ(metrics.distance_unit, "m");
    EXPECT_GT(metrics.depth.mae, 0.0);
    EXPECT_LT(metrics.depth.mae, 1.0) << "a dense fill of 40 exact samples should be within a metre";
    EXPECT_GT(metrics.depth.delta3, 0.0);
    EXPECT_EQ(ReadLines(dir / baseline / "per_frame.csv").size(), 7u);  // header + 6 frames
    // Colour pngs for people, the metric maps themselves (float32 metres) for the report's figures.
    for (const char* suffix : {"_depth_color.png", "_gt_color.png", "_error_color.png", "_rgb.png", "_depth.npy",
                               "_gt.npy", "_sparse.npy"})
      EXPECT_TRUE(fs::exists(dir / baseline / "images" / (std::string("synth_test_000_0") + suffix))) << suffix;
    // No file there is named like infer's metric depth pngs (depth/<stem>.png) while being a colour map.
    EXPECT_FALSE(fs::exists(dir / baseline / "images" / "synth_test_000_0_depth.png"));
    const cv::Mat color = cv::imread((dir / baseline / "images" / "synth_test_000_0_depth_color.png").string(),
                                     cv::IMREAD_UNCHANGED);
    EXPECT_EQ(color.type(), CV_8UC3) << "a colour map";
    EXPECT_FALSE(fs::exists(dir / baseline / "images" / "synth_test_000_0_confidence.npy")) << "baselines have none";
  }
  // Without Python (an interpreter that does not exist) the report says so in one line and still writes
  // its tables and the figures' data; --python and RAYFUSION_PYTHON both pick the interpreter.
  const std::vector<std::string> report_args = {"report", (dir / "nearest").string(), (dir / "ip_basic").string(),
                                                "--output", (dir / "report").string()};
  std::vector<std::string> no_python = report_args;
  no_python.insert(no_python.end(), {"--python", "/nonexistent/python3"});
  const auto report = RunRayfusion(no_python);
  ASSERT_EQ(report.code, 0) << report.err;
  EXPECT_NE(report.out.find("| nearest |"), std::string::npos) << report.out;
  EXPECT_NE(report.out.find("| ip_basic |"), std::string::npos);
  EXPECT_NE(report.out.find("report: figures not drawn: no Python interpreter at '/nonexistent/python3'"), std::string::npos)
      << report.out;
  for (const char* file : {"table.md", "table.json", "per_frame_mae.csv", "report_data.json"})
    EXPECT_TRUE(fs::exists(dir / "report" / file)) << file;
  EXPECT_FALSE(fs::exists(dir / "report" / "metrics.png"));
  EXPECT_EQ(ReadLines(dir / "report" / "per_frame_mae.csv").size(), 13u) << "header + 6 frames of each baseline";
  ::setenv("RAYFUSION_PYTHON", "/nonexistent/env/python3", 1);
  const auto by_env = RunRayfusion(report_args);
  ::unsetenv("RAYFUSION_PYTHON");
  ASSERT_EQ(by_env.code, 0) << by_env.err;
  EXPECT_NE(by_env.out.find("no Python interpreter at '/nonexistent/env/python3'"), std::string::npos) << by_env.out;

  // With Debian's python3-matplotlib: the figures, maps of the saved frame included (found in images/).
  if (const std::string reason = PlottingUnavailableReason(DefaultPythonInterpreter()); !reason.empty()) {
    std::cout << "[ SKIPPED  ] the matplotlib figures: " << reason << "\n";
  } else {
    const auto drawn = RunRayfusion(report_args);
    ASSERT_EQ(drawn.code, 0) << drawn.err;
    for (const char* figure : {"metrics.png", "per_frame_mae.png", "maps_synth_test_000_0.png"}) {
      const fs::path png = dir / "report" / figure;
      EXPECT_NE(drawn.out.find("wrote " + png.string()), std::string::npos) << drawn.out;
      ASSERT_TRUE(fs::exists(png)) << png;
      EXPECT_GT(fs::file_size(png), 1000u) << png;
      EXPECT_EQ(ReadTextFile(png).compare(0, 8, "\x89PNG\r\n\x1a\n", 8), 0) << png;
    }
  }

  // Exactly one of --checkpoint and --baseline; an unknown baseline lists the known ones.
  std::vector<std::string> none = {"eval", "--output", (dir / "x").string()};
  none.insert(none.end(), common.begin(), common.end());
  EXPECT_EQ(RunRayfusion(none).code, 1);
  std::vector<std::string> unknown = {"eval", "--baseline", "bilinear", "--output", (dir / "y").string()};
  unknown.insert(unknown.end(), common.begin(), common.end());
  const auto u = RunRayfusion(unknown);
  EXPECT_EQ(u.code, 1);
  EXPECT_NE(u.err.find("nearest"), std::string::npos) << u.err;
}

// The report states whether fusion beats single-view and the models beat the best baseline.
TEST(ReportCommand, SaysWhetherFusionBeatsSingleViewAndTheModelsTheBaselines) {
  testing::TempDir dir;
  auto write = [&](const std::string& name, const std::string& method, double mae) {
    MetricsRecord record;
    record.method = method;
    record.depth.mae = mae;
    record.depth.rmse = 0.2;
    record.frames = 4;
    record.distance_unit = "m";
    record.inverse_unit = "1/m";
    EnsureDirectory(dir / name);
    WriteMetricsRecord(dir / name / "metrics.json", record);
    return (dir / name).string();
  };
  const std::string nearest = write("nearest", "nearest", 0.109), ip = write("ip", "ip_basic", 0.188);
  const std::string single = write("single", "rayfusion (single-view)", 0.0964);
  const std::string worse = write("fused_worse", "rayfusion", 0.0989), better = write("fused_better", "rayfusion", 0.09);
  const auto r = RunRayfusion({"report", nearest, ip, single, worse, "--output", (dir / "report").string()});
  ASSERT_EQ(r.code, 0) << r.err;
  const std::string md = ReadTextFile(dir / "report" / "table.md");
  EXPECT_NE(md.find("- fusion does not beat single-view (rayfusion): MAE 0.0989 against 0.0964 m"), std::string::npos) << md;
  EXPECT_NE(md.find("- rayfusion (single-view) beats the best interpolation baseline (nearest): MAE 0.0964 against 0.1090 m"),
            std::string::npos) << md;
  const auto b = RunRayfusion({"report", nearest, single, better});
  ASSERT_EQ(b.code, 0) << b.err;
  EXPECT_NE(b.out.find("- fusion beats single-view (rayfusion): MAE 0.0900 against 0.0964 m"), std::string::npos) << b.out;
  // Baselines alone: the report runs and has no findings.
  const auto baselines = RunRayfusion({"report", nearest, ip});
  ASSERT_EQ(baselines.code, 0) << baselines.err;
  EXPECT_EQ(baselines.out.find("- "), std::string::npos) << baselines.out;
}

TEST(EvalCommand, ReconstructionWritesMeshesAndAMetricsBlockPerSequence) {
  testing::TempDir dir;
  SyntheticOptions o = testing::TinySyntheticOptions(0, 0, 2, 3, 64, 48);
  GenerateSyntheticDataset(o, dir / "data");
  std::vector<std::string> args = {"eval", "--baseline", "nearest", "--output", (dir / "eval").string(), "--reconstruction",
                                   "--config", (testing::SourceDir() / "configs" / "synthetic.yaml").string(),
                                   "data.root=" + (dir / "data").string(), "data.sparse.num_points=200",
                                   "eval.reconstruction.max_depth_m=8", "eval.reconstruction.voxel_size_m=0.08",
                                   "eval.reconstruction.truncation_m=0.24", "system.log_level=warn"};
  const auto r = RunRayfusion(args);
  if (!Open3DAvailable()) {
    EXPECT_EQ(r.code, 1);
    EXPECT_NE(r.err.find("built without Open3D; install libopen3d-dev and reconfigure"), std::string::npos) << r.err;
    GTEST_SKIP() << Open3DMissingMessage();
  }
  ASSERT_EQ(r.code, 0) << r.err;
  const fs::path metrics_path = dir / "eval" / "metrics.json";
  const MetricsRecord metrics = ReadMetricsRecord(metrics_path);
  EXPECT_EQ(MetricsRecordToJson(metrics, MetricsLayout::kEvaluation), nlohmann::json::parse(ReadTextFile(metrics_path)));
  ASSERT_TRUE(metrics.reconstruction.has_value()) << ReadTextFile(metrics_path);
  const ReconstructionRecord& rec = *metrics.reconstruction;
  EXPECT_EQ(rec.sequences_scored, 2);
  EXPECT_DOUBLE_EQ(rec.options.voxel_size_m, 0.08);
  EXPECT_DOUBLE_EQ(rec.options.fscore_threshold_m, 0.05);
  ASSERT_EQ(rec.sequences.size(), 2u);
  double fscore_sum = 0.0;
  for (const auto& seq : rec.sequences) {
    EXPECT_EQ(seq.frames_integrated, 3) << seq.sequence_id;
    EXPECT_TRUE(seq.error.empty()) << seq.error;
    // A dense fill of 200 exact samples is close to GT: most of the surface within 5 cm at 8 cm voxels.
    EXPECT_GT(seq.metrics.fscore, 0.3) << seq.sequence_id;
    EXPECT_LE(seq.metrics.fscore, 1.0);
    EXPECT_GT(seq.metrics.accuracy_m, 0.0);
    EXPECT_LT(seq.metrics.accuracy_m, 0.5);
    fscore_sum += seq.metrics.fscore;
    for (const fs::path& mesh : {seq.pred_mesh, seq.gt_mesh}) {
      const fs::path path = dir / "eval" / mesh;
      EXPECT_TRUE(mesh.is_relative()) << mesh;
      EXPECT_TRUE(fs::exists(path)) << path;
      EXPECT_EQ(ReadTextFile(path).rfind("ply\n", 0), 0u) << path;
    }
  }
  EXPECT_NEAR(rec.mean.fscore, fscore_sum / 2, 1e-9);
  EXPECT_TRUE(fs::exists(dir / "eval" / "meshes" / "synth_test_000_gt.ply"));
  EXPECT_TRUE(fs::exists(dir / "eval" / "meshes" / "synth_test_001_pred.ply"));

  // A truncation band thinner than a voxel is refused, naming the key.
  args[4] = (dir / "bad").string();
  args.push_back("eval.reconstruction.truncation_m=0.01");
  const auto bad = RunRayfusion(args);
  EXPECT_EQ(bad.code, 1);
  EXPECT_NE(bad.err.find("eval.reconstruction.truncation_m"), std::string::npos) << bad.err;
}

// Every frame loop (models and baselines alike) refuses a sequence that changes size, naming the frame.
TEST(EvalCommand, FramesOfMixedSizesInOneSequenceAreRefusedNamingTheFrame) {
  testing::TempDir dir;
  SyntheticOptions o = testing::TinySyntheticOptions(0, 0, 1, 3);
  GenerateSyntheticDataset(o, dir / "data");
  testing::WriteFolderRecording(dir / "data" / "scans" / "synth_test_000", dir / "recording", 3);
  const std::vector<std::string> args = {"eval", "--baseline", "nearest", "--output", (dir / "eval").string(),
                                         "data.name=folder", "data.root=" + (dir / "recording").string(),
                                         "data.eval_sparse.policy=dataset", "system.log_level=warn"};
  ASSERT_EQ(RunRayfusion(args).code, 0) << "the unchanged recording evaluates";
  testing::ResizeFolderFrame(dir / "recording", "1", cv::Size(40, 30));
  const auto r = RunRayfusion(args);
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("folder: sequence 'recording' frame 1 (id 1) is 40x30 but its frame 0 (id 0) is 48x32"),
            std::string::npos)
      << r.err;
}

}  // namespace
}  // namespace rayfusion
