#include "eval/report.h"

#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>

#include <filesystem>
#include <nlohmann/json.hpp>

#include "core/error.h"
#include "core/file_util.h"
#include "eval/eval_images.h"
#include "eval/npy_file.h"
#include "support/testing.h"

namespace rayfusion {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

// A metrics record of `method` with these MAE / RMSE and the other metrics fixed, in metres.
MetricsRecord Record(const std::string& method, double mae, double rmse, int64_t frames) {
  MetricsRecord r;
  r.method = method;
  r.depth.mae = mae;
  r.depth.rmse = rmse;
  r.depth.imae = 0.05;
  r.depth.irmse = 0.09;
  r.frames = frames;
  r.distance_unit = "m";
  r.inverse_unit = "1/m";
  return r;
}

// A log.jsonl "val" record as the trainer writes it.
std::string ValLine(int64_t step, double mae, double rmse, int64_t frames, const std::string& distance_unit = "m",
                    const std::string& inverse_unit = "1/m") {
  MetricsRecord r = Record("", mae, rmse, frames);
  r.distance_unit = distance_unit;
  r.inverse_unit = inverse_unit;
  json j = MetricsRecordToJson(r, MetricsLayout::kValidation);
  j["type"] = "val";
  j["step"] = step;
  return j.dump() + "\n";
}

// One row of per_frame.csv.
FrameResult Row(int64_t index, bool fused, int64_t valid_pixels, double mae, double rmse) {
  FrameResult f;
  f.sequence_id = "seq_a";
  f.frame_id = std::to_string(index);
  f.index = index;
  f.fused = fused;
  f.sparse_points = 25;
  f.metrics = {mae, rmse, 0.01, 0.02, 0.03, 0.9, 0.0, 0.0, valid_pixels};
  f.time_s = 0.5;
  return f;
}

TEST(NpyFile, RoundTripsAFloatMapWithAnAlignedHeaderAndRefusesACutFile) {
  testing::TempDir dir;
  cv::Mat map(3, 5, CV_32F);
  for (int i = 0; i < 15; ++i) map.at<float>(i / 5, i % 5) = 0.25f * i - 1.0f;
  const fs::path path = dir / "m.npy";
  WriteNpyFloat32(path, map);
  const std::string bytes = ReadTextFile(path);
  ASSERT_EQ(bytes.substr(0, 6), std::string("\x93NUMPY", 6));
  const size_t header = static_cast<unsigned char>(bytes[8]) | (static_cast<unsigned char>(bytes[9]) << 8);
  EXPECT_EQ((10 + header) % 64, 0u) << "the format asks for a data offset that is a multiple of 64";
  EXPECT_NE(bytes.find("'descr': '<f4', 'fortran_order': False, 'shape': (3, 5)"), std::string::npos);
  EXPECT_EQ(bytes.size(), 10 + header + 15 * sizeof(float));
  const cv::Mat back = ReadNpyFloat32(path);
  ASSERT_EQ(back.size(), map.size());
  EXPECT_EQ(cv::countNonZero(back != map), 0);

  fs::resize_file(path, bytes.size() - 4);
  const std::string err = testing::ErrorMessageOf([&] { ReadNpyFloat32(path); });
  EXPECT_NE(err.find(path.string()), std::string::npos) << err;
  EXPECT_NE(err.find("truncated"), std::string::npos) << err;
}

TEST(ReportTable, DistanceBandsGetTheirOwnTableWithEmptyCellsWhereARowHasNone) {
  MetricsRecord fused = Record("rayfusion", 0.5, 2.5, 20), nearest = Record("nearest", 0.7, 3.3, 20);
  DistanceBandMetrics near_band{0, 20, {}, 20}, far_band{20, 40, {}, 20};  // min_m, max_m, mean, frames
  near_band.mean.mae = 0.25;
  near_band.mean.imae = 0.0125;
  far_band.mean.mae = 1.5;
  fused.bands = {near_band, far_band};
  nearest.bands = {near_band};
  nearest.bands[0].mean.mae = 0.375;
  const std::string md = ReportMarkdown({fused, nearest});
  EXPECT_NE(md.find("| method | MAE 0-20 m (m) | iMAE 0-20 m (1/m) | MAE 20-40 m (m) | iMAE 20-40 m (1/m) |"),
            std::string::npos) << md;
  EXPECT_NE(md.find("| rayfusion | 0.2500 | 0.0125 | 1.5000 | 0.0000 |"), std::string::npos) << md;
  EXPECT_NE(md.find("| nearest | 0.3750 | 0.0125 |  |  |"), std::string::npos) << md;
  EXPECT_EQ(DistanceBandsMarkdown({Record("a", 1, 1, 1)}), "") << "no bands, no table";
}

TEST(ReportData, TrainingCurvesContinueTheTimeAxisAcrossAResumeAndSkipACutLine) {
  testing::TempDir dir;
  testing::WriteFile(dir / "log.jsonl",
                     "{\"type\": \"train\", \"step\": 10, \"loss\": 4.0, \"lr\": 0.001, \"elapsed_s\": 10.0}\n" +
                         ValLine(10, 0.5, 0.7, 20) +
                         "{\"type\": \"train\", \"step\": 20, \"loss\": 2.0, \"lr\": 0.001, \"elapsed_s\": 20.0}\n"
                         "{\"type\": \"train\", \"step\": 30, \"loss\": 1.0, \"lr\": 0.0005, \"elapsed_s\": 5.0}\n" +  // resumed
                         ValLine(30, 0.25, 0.4, 20, "mm", "1/km") + "{\"type\": \"train\", \"step\": 40, \"loss\"");
  const TrainingCurves c = ReadTrainingCurves((dir / "log.jsonl").string());
  ASSERT_EQ(c.train.size(), 3u);
  EXPECT_DOUBLE_EQ(c.train[1].elapsed_s, 20.0);
  EXPECT_DOUBLE_EQ(c.train[2].elapsed_s, 25.0) << "a resumed run's clock restarts at 0: 20 s before it + 5 s";
  EXPECT_DOUBLE_EQ(c.train[2].lr, 0.0005);
  ASSERT_EQ(c.val.size(), 2u);
  EXPECT_DOUBLE_EQ(c.val[1].mae, 0.25);
  EXPECT_EQ(c.val_unit, "mm");

  testing::WriteFile(dir / "empty.jsonl", "{\"type\": \"distributed\"}\n");
  const std::string err = testing::ErrorMessageOf([&] { ReadTrainingCurves((dir / "empty.jsonl").string()); });
  EXPECT_NE(err.find("empty.jsonl: no training or validation records"), std::string::npos) << err;
}

// Two eval folders as `rayfusion eval --save-images` writes them: a model (with confidence) and a baseline.
struct ReportFixture {
  testing::TempDir dir;
  std::vector<std::string> eval_dirs;
  std::vector<MetricsRecord> rows;
  std::string log;

  ReportFixture() {
    const cv::Size size(40, 30);
    cv::Mat gt(size, CV_32F), rgb(size, CV_8UC3), sparse = cv::Mat::zeros(size, CV_32F);
    for (int y = 0; y < size.height; ++y)
      for (int x = 0; x < size.width; ++x) {
        gt.at<float>(y, x) = y < 3 ? 0.0f : 1.0f + 0.05f * x;  // three rows without GT
        rgb.at<cv::Vec3b>(y, x) = cv::Vec3b(6 * x, 8 * y, 100);
      }
    for (int y = 4; y < size.height; y += 6)
      for (int x = 1; x < size.width; x += 7) sparse.at<float>(y, x) = gt.at<float>(y, x);
    const std::vector<std::pair<std::string, std::string>> methods = {{"fused", "rayfusion"}, {"nearest", "nearest"}};
    for (const auto& [folder, method] : methods) {
      const fs::path eval = dir / folder;
      eval_dirs.push_back(eval.string());
      const double mae = method == "nearest" ? 0.2 : 0.1;
      fs::create_directories(eval);
      WriteMetricsRecord(eval / "metrics.json", Record(method, mae, 2 * mae, 2));
      rows.push_back(ReadMetricsRecord(eval / "metrics.json"));
      AtomicWriteFile(eval / "per_frame.csv", PerFrameCsv({Row(0, false, 1000, mae, 0.3),
                                                           Row(1, true, 0, 0.0, 0.0),  // no GT: not scored
                                                           Row(2, true, 1000, mae / 2, 0.2)}));
      const cv::Mat pred = gt * 1.02 + 0.01;
      const cv::Mat confidence = method == "nearest" ? cv::Mat() : cv::Mat(size, CV_32F, cv::Scalar(0.75f));
      WriteEvalImages(eval / "images", {EvalImageStem("seq_a", "0"), rgb, pred, gt, sparse, confidence}, VisualizationOptions{});
    }
    log = (dir / "log.jsonl").string();
    testing::WriteFile(log,
                       "{\"type\": \"train\", \"step\": 1, \"loss\": 8.0, \"lr\": 0.001, \"elapsed_s\": 1.5}\n"
                       "{\"type\": \"train\", \"step\": 2, \"loss\": 3.0, \"lr\": 0.001, \"elapsed_s\": 2.5}\n" +
                           ValLine(2, 0.3, 0.5, 4));
  }
};

TEST(ReportData, WritesTheTablesPerFrameMaeCurvesAndTheMapFramesThePlotScriptReads) {
  ReportFixture f;
  ReportOptions options;
  options.eval_dirs = f.eval_dirs;
  options.training_log = f.log;
  const fs::path out = f.dir / "report";
  const ReportData data = WriteReportData(options, f.rows, out.string());
  EXPECT_TRUE(data.messages.empty()) << data.messages[0];
  EXPECT_NE(ReadTextFile(out / "table.md").find("| nearest | 0.2000 | 0.4000 |"), std::string::npos);
  EXPECT_EQ(json::parse(ReadTextFile(out / "table.json")).size(), 2u);

  const std::vector<std::string> per_frame = ReadLines(out / "per_frame_mae.csv");
  ASSERT_EQ(per_frame.size(), 5u) << "header + 2 scored frames of each method (the frame without GT left out)";
  EXPECT_EQ(per_frame[0], StrCat("method,sequence,frame,index,fused,", MetricKey(DepthMetric::kMae), ",",
                                  MetricKey(DepthMetric::kRmse)));
  EXPECT_EQ(per_frame[1], "rayfusion,seq_a,0,0,0,0.1,0.3");
  EXPECT_EQ(per_frame[2], "rayfusion,seq_a,2,2,1,0.05,0.2");
  EXPECT_EQ(per_frame[4], "nearest,seq_a,2,2,1,0.1,0.2");

  const std::vector<std::string> train = ReadLines(out / "training_loss.csv");
  ASSERT_EQ(train.size(), 3u);
  EXPECT_EQ(train[0], "step,elapsed_s,loss,lr");
  EXPECT_EQ(train[2], "2,2.5,3,0.001");
  const std::vector<std::string> val = ReadLines(out / "validation.csv");
  ASSERT_EQ(val.size(), 2u);
  EXPECT_EQ(val[1], "2,0.3,0.5,4");

  const json manifest = json::parse(ReadTextFile(out / "report_data.json"));
  EXPECT_EQ(manifest["units"]["distance"], "m");
  EXPECT_EQ(manifest["units"]["maps"], "m");
  EXPECT_EQ(manifest["methods"], json({"rayfusion", "nearest"}));
  EXPECT_EQ(manifest["figures"]["training_curves"], "training_curves.png");
  EXPECT_EQ(manifest["figures"]["per_frame_mae"], "per_frame_mae.png");
  EXPECT_EQ(manifest["figures"]["metrics"], "metrics.png");
  // The plotted metrics, from the one list of them (kDepthMetricFields): keys and labels with units.
  EXPECT_EQ(manifest["metrics"], json::parse(R"json([{"key": "mae", "label": "MAE (m)"}, {"key": "rmse", "label": "RMSE (m)"},
      {"key": "imae", "label": "iMAE (1/m)"}, {"key": "irmse", "label": "iRMSE (1/m)"}])json"));
  const std::string table_md = ReadTextFile(out / "table.md");
  EXPECT_NE(table_md.find("| method | MAE (m) | RMSE (m) | iMAE (1/m) | iRMSE (1/m) | REL | delta<1.25 | frames | s/frame |"),
            std::string::npos)
      << table_md;
  ASSERT_EQ(manifest["maps"].size(), 1u) << "the images/ folders are found without --images";
  const json& frame = manifest["maps"][0];
  EXPECT_EQ(frame["stem"], "seq_a_0");
  EXPECT_EQ(frame["figure"], "maps_seq_a_0.png");
  for (const char* key : {"gt", "rgb", "sparse"}) EXPECT_TRUE(fs::exists(frame[key].get<std::string>())) << key;
  ASSERT_EQ(frame["methods"].size(), 2u);
  EXPECT_EQ(frame["methods"][0]["method"], "rayfusion") << "labelled by the eval folder's metrics.json";
  EXPECT_TRUE(frame["methods"][0]["confidence"].is_string());
  EXPECT_TRUE(frame["methods"][1]["confidence"].is_null()) << "baselines have no confidence";
  // The maps are the metric depth itself, not a picture of it.
  const cv::Mat depth = ReadNpyFloat32(frame["methods"][0]["depth"].get<std::string>());
  EXPECT_NEAR(depth.at<float>(10, 20), (1.0f + 0.05f * 20) * 1.02f + 0.01f, 1e-5);

  // An image folder of an older eval (pngs only) is named and left out; no training log, no curves.
  fs::create_directories(f.dir / "old" / "images");
  cv::imwrite((f.dir / "old" / "images" / "seq_a_0_depth.png").string(), cv::Mat::zeros(4, 4, CV_8UC3));
  options.training_log.clear();
  options.image_dirs = {(f.dir / "old" / "images").string(), f.eval_dirs[1] + "/images"};
  const ReportData old = WriteReportData(options, f.rows, (f.dir / "report2").string());
  ASSERT_EQ(old.messages.size(), 1u);
  EXPECT_NE(old.messages[0].find("old/images has no <stem>_depth.npy maps"), std::string::npos) << old.messages[0];
  const json manifest2 = json::parse(ReadTextFile(f.dir / "report2" / "report_data.json"));
  EXPECT_FALSE(manifest2["figures"].contains("training_curves"));
  EXPECT_TRUE(manifest2["training_loss"].is_null());
  ASSERT_EQ(manifest2["maps"][0]["methods"].size(), 1u);
  EXPECT_EQ(manifest2["maps"][0]["methods"][0]["method"], "nearest");
}

bool IsPng(const fs::path& path) {
  return fs::exists(path) && fs::file_size(path) > 1000 && ReadTextFile(path).compare(0, 8, "\x89PNG\r\n\x1a\n", 8) == 0;
}

TEST(ReportFigures, MatplotlibDrawsEveryFigureAsAPngAtLeastAsLargeAsTheFrames) {
  const std::string python = DefaultPythonInterpreter();
  if (const std::string reason = PlottingUnavailableReason(python); !reason.empty()) GTEST_SKIP() << reason;
  ReportFixture f;
  ReportOptions options;
  options.eval_dirs = f.eval_dirs;
  options.training_log = f.log;
  const fs::path out = f.dir / "report";
  WriteReportData(options, f.rows, out.string());
  const FigureResult r = DrawReportFigures(out.string(), python, DefaultPlotScript());
  ASSERT_TRUE(r.drawn) << r.skipped_reason;
  EXPECT_EQ(r.figures.size(), 4u);
  for (const char* name : {"training_curves.png", "metrics.png", "per_frame_mae.png", "maps_seq_a_0.png"})
    EXPECT_TRUE(IsPng(out / name)) << name;
  const cv::Mat maps = cv::imread((out / "maps_seq_a_0.png").string());
  EXPECT_GE(maps.cols, 3 * 40) << "three panels of at least the frame's width";
  EXPECT_GE(maps.rows, 3 * 30) << "RGB / sparse / GT row and one row per method";

  // The script failing for another reason is an error naming its log, not a silent tables-only report.
  fs::remove(f.eval_dirs[0] + "/images/seq_a_0_depth.npy");
  const std::string err = testing::ErrorMessageOf([&] { DrawReportFigures(out.string(), python, DefaultPlotScript()); });
  EXPECT_NE(err.find("plot_report.py failed"), std::string::npos) << err;
  EXPECT_NE(err.find("plot_report.log"), std::string::npos) << err;
}

TEST(ReportFigures, WithoutPythonTheReasonNamesTheInterpreterAndNothingIsDrawn) {
  testing::TempDir dir;
  const FigureResult r = DrawReportFigures(dir.path().string(), "/nonexistent/python3", DefaultPlotScript());
  EXPECT_FALSE(r.drawn);
  EXPECT_TRUE(r.figures.empty());
  EXPECT_NE(r.skipped_reason.find("no Python interpreter at '/nonexistent/python3'"), std::string::npos) << r.skipped_reason;
  EXPECT_NE(r.skipped_reason.find("python3-matplotlib"), std::string::npos) << r.skipped_reason;
  EXPECT_FALSE(PlottingUnavailableReason("/nonexistent/python3").empty());
  // An interpreter without matplotlib: /bin/false stands in for one whose import fails, and a script that
  // exits as plot_report.py does when its import fails for the figures.
  EXPECT_NE(PlottingUnavailableReason("/bin/false").find("cannot import matplotlib"), std::string::npos);
  testing::WriteFile(dir / "python3", "#!/bin/sh\nexit 3\n");
  fs::permissions(dir / "python3", fs::perms::owner_all);
  const FigureResult no_matplotlib = DrawReportFigures(dir.path().string(), (dir / "python3").string(), DefaultPlotScript());
  EXPECT_FALSE(no_matplotlib.drawn);
  EXPECT_NE(no_matplotlib.skipped_reason.find("cannot import matplotlib (apt-get install python3-matplotlib"), std::string::npos)
      << no_matplotlib.skipped_reason;
}

}  // namespace
}  // namespace rayfusion
