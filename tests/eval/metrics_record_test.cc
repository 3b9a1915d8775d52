#include "eval/metrics_record.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "core/error.h"
#include "core/file_util.h"
#include "support/reader_test_util.h"
#include "support/testing.h"

namespace rayfusion {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

// metrics.json as `rayfusion eval --baseline nearest --reconstruction` wrote it before the metrics record
// existed (the second sequence, not scored, as that writer wrote one with an error).
constexpr const char* kOldEvalMetrics = R"({
  "data_notes": ["synth_test_002: frame 4 has no GT: left out"],
  "delta1": 0.9684787326388888, "delta2": 0.9856228298611112, "delta3": 0.9871961805555555,
  "eval_range_m": [0.0, 8.0],
  "frames": 6,
  "imae": 0.019245357608571503, "irmse": 0.07224295086167903, "mae": 0.10852219512970702,
  "method": "nearest",
  "notes": [],
  "peak_rss_mib": 216.42578125,
  "reconstruction": {
    "convention": "points = mesh vertices thinned on a downsample_m grid; accuracy = mean pred->GT distance, completeness = mean GT->pred, chamfer = their mean, precision / recall = fraction of pred / GT points closer than fscore_threshold_m, F = 2PR/(P+R); mean = average over scored sequences; null distance = nothing reconstructed; frames without a valid pose are not integrated",
    "downsample_m": 0.02, "fscore_threshold_m": 0.05, "mask_pred_to_gt": false, "max_depth_m": 8.0,
    "mean": {"accuracy_m": 0.05510492596736507, "chamfer_m": 0.04590785613091519, "completeness_m": 0.03671078629446532,
             "fscore": 0.7142498287645306, "gt_points": 3270, "gt_vertices": 3338, "precision": 0.6692409532215358,
             "pred_points": 4532, "pred_vertices": 4983, "recall": 0.7657492354740061},
    "open3d_version": "0.16.1",
    "sequences": [
      {"accuracy_m": 0.05510492596736507, "chamfer_m": 0.04590785613091519, "completeness_m": 0.03671078629446532,
       "frames_integrated": 3, "frames_without_gt": 0, "frames_without_pose": 0, "fscore": 0.7142498287645306,
       "gt_mesh": "meshes/synth_test_000_gt.ply", "gt_points": 3270, "gt_vertices": 3338, "precision": 0.6692409532215358,
       "pred_mesh": "meshes/synth_test_000_pred.ply", "pred_points": 4532, "pred_vertices": 4983,
       "recall": 0.7657492354740061, "sequence": "synth_test_000", "time_s": 1.334031296},
      {"error": "no frame with a valid pose", "frames_integrated": 0, "frames_without_gt": 0, "frames_without_pose": 3,
       "sequence": "synth_test_001", "time_s": 0.01}
    ],
    "sequences_scored": 1, "time_s": 1.344031296, "truncation_m": 0.24,
    "units": {"accuracy_m": "m", "chamfer_m": "m", "completeness_m": "m", "fscore": "fraction", "precision": "fraction",
              "recall": "fraction"},
    "voxel_size_m": 0.08
  },
  "rel": 0.0531090511644999, "rmse": 0.3070757566082384,
  "time_per_frame_s": 0.003050230166666667,
  "units": {"imae": "1/m", "irmse": "1/m", "mae": "m", "rmse": "m"}
})";

// A log.jsonl "val" record as the trainer wrote it before the metrics record existed.
constexpr const char* kOldValRecord =
    R"({"delta1":0.81,"epoch":1,"frames":20,"imae":0.05,"irmse":0.09,"mae":31.5,"rel":0.04,"rmse":52.25,)"
    R"("seconds":3.5,"step":40,"type":"val","units":"mm, 1/km","weights":"averaged"})";

EvaluationResult SomeResult() {
  EvaluationResult r;
  r.method = "rayfusion (single-view)";
  r.mean = {0.125, 0.25, 0.0625, 0.5, 0.03125, 0.9, 0.95, 0.99, 1234};
  r.frames = 7;
  r.mean_time_s = 0.75;
  r.notes = {"sequence s0 frame 3: pose jump of 2 m, run single-view"};
  return r;
}

TEST(MetricsRecord, ReadsAnOldMetricsJsonAndWritesItBackUnchanged) {
  const json old = json::parse(kOldEvalMetrics);
  const MetricsRecord r = MetricsRecordFromJson(old, "metrics.json");
  EXPECT_EQ(r.method, "nearest");
  EXPECT_DOUBLE_EQ(r.depth.mae, 0.10852219512970702);
  EXPECT_DOUBLE_EQ(r.depth.delta3, 0.9871961805555555);
  EXPECT_EQ(r.frames, 6);
  EXPECT_EQ(r.distance_unit, "m");
  EXPECT_EQ(r.inverse_unit, "1/m");
  EXPECT_DOUBLE_EQ(r.depth_max_m, 8.0);
  EXPECT_DOUBLE_EQ(r.peak_rss_mib, 216.42578125);
  ASSERT_EQ(r.data_notes.size(), 1u);
  ASSERT_TRUE(r.reconstruction.has_value());
  const ReconstructionRecord& rec = *r.reconstruction;
  EXPECT_EQ(rec.sequences_scored, 1);
  EXPECT_DOUBLE_EQ(rec.options.voxel_size_m, 0.08);
  EXPECT_EQ(rec.open3d_version, "0.16.1");
  ASSERT_EQ(rec.sequences.size(), 2u);
  EXPECT_EQ(rec.sequences[0].pred_mesh, fs::path("meshes/synth_test_000_pred.ply"));
  EXPECT_EQ(rec.sequences[0].metrics.gt_points, 3270);
  EXPECT_EQ(rec.sequences[1].error, "no frame with a valid pose");
  EXPECT_EQ(rec.sequences[1].frames_without_pose, 3);
  // The one writer gives back the very same document: old files and new ones have one layout.
  EXPECT_EQ(MetricsRecordToJson(r, MetricsLayout::kEvaluation), old);
}

TEST(MetricsRecord, DistanceBandsRoundTripThroughMetricsJson) {
  EvaluationResult result = SomeResult();
  DistanceBandMetrics near{0, 20, {}, 7}, far{40, 80, {}, 3};  // min_m, max_m, mean, frames
  near.mean.mae = 310.5;
  near.mean.imae = 2.25;
  near.mean.valid_pixels = 9000;
  far.mean.rmse = 4100.0;
  result.bands = {near, far};
  MetricOptions metric;
  metric.units = "mm";
  const MetricsRecord record = MakeMetricsRecord(result, metric);
  const json j = MetricsRecordToJson(record, MetricsLayout::kEvaluation);
  ASSERT_TRUE(j.contains("distance_bands"));
  EXPECT_EQ(j["distance_bands"][0]["range_m"], json::array({0.0, 20.0}));
  EXPECT_DOUBLE_EQ(j["distance_bands"][0]["mae"].get<double>(), 310.5);
  EXPECT_EQ(j["distance_bands"][1]["frames"].get<int64_t>(), 3);
  const MetricsRecord back = MetricsRecordFromJson(j, "metrics.json");
  ASSERT_EQ(back.bands.size(), 2u);
  EXPECT_DOUBLE_EQ(back.bands[0].mean.imae, 2.25);
  EXPECT_EQ(back.bands[0].mean.valid_pixels, 9000);
  EXPECT_DOUBLE_EQ(back.bands[1].min_m, 40.0);
  EXPECT_EQ(MetricsRecordToJson(back, MetricsLayout::kEvaluation), j);
  EXPECT_FALSE(MetricsRecordToJson(MakeMetricsRecord(SomeResult(), metric), MetricsLayout::kEvaluation).contains("distance_bands"))
      << "no bands asked, none written";
  json bad = j;
  bad["distance_bands"][0]["range_m"] = "near";
  testing::ExpectErrorContaining([&] { MetricsRecordFromJson(bad, "m.json"); }, {"m.json", "distance_bands[0]", "range_m"});
}

TEST(MetricsRecord, ReadsAnOldValidationRecordAndWritesTheSameMetricFields) {
  const json old = json::parse(kOldValRecord);
  ASSERT_TRUE(HasDepthMetrics(old));
  EXPECT_FALSE(HasDepthMetrics(json::parse(R"({"type": "train", "step": 40, "loss": 2.5})")));
  const MetricsRecord r = MetricsRecordFromJson(old, "log.jsonl");
  EXPECT_DOUBLE_EQ(r.depth.mae, 31.5);
  EXPECT_DOUBLE_EQ(r.depth.delta1, 0.81);
  EXPECT_EQ(r.frames, 20);
  EXPECT_EQ(r.distance_unit, "mm");
  EXPECT_EQ(r.inverse_unit, "1/km");
  json written = MetricsRecordToJson(r, MetricsLayout::kValidation);
  for (const char* extra : {"type", "step", "epoch", "seconds", "weights"}) written[extra] = old[extra];
  EXPECT_EQ(written, old);
}

TEST(MetricsRecord, RoundTripsEveryFieldThroughEachLayout) {
  MetricOptions metric;
  metric.units = "mm";
  metric.depth_min_m = 0.1;
  metric.depth_max_m = 10.0;
  MetricsRecord r = MakeMetricsRecord(SomeResult(), metric);
  EXPECT_EQ(r.distance_unit, "mm");
  EXPECT_EQ(r.inverse_unit, "1/km");
  EXPECT_GT(r.peak_rss_mib, 0.0);
  r.data_notes = {"frame 2 left out"};
  ReconstructionRecord rec;
  rec.mean.accuracy_m = std::numeric_limits<double>::infinity();  // nothing reconstructed
  rec.mean.precision = std::numeric_limits<double>::quiet_NaN();
  rec.sequences.resize(1);
  rec.sequences[0].sequence_id = "s0";
  rec.sequences[0].metrics.fscore = 0.5;
  rec.options.mask_pred_to_gt = true;
  r.reconstruction = rec;

  const json j = MetricsRecordToJson(r, MetricsLayout::kEvaluation);
  EXPECT_TRUE(j["reconstruction"]["mean"]["accuracy_m"].is_null()) << "JSON has no infinity";
  const MetricsRecord back = MetricsRecordFromJson(json::parse(j.dump()), "metrics.json");
  EXPECT_EQ(MetricsRecordToJson(back, MetricsLayout::kEvaluation), j);
  EXPECT_EQ(back.method, r.method);
  EXPECT_DOUBLE_EQ(back.depth.irmse, 0.5);
  EXPECT_DOUBLE_EQ(back.depth.delta2, 0.95);
  EXPECT_EQ(back.depth.valid_pixels, 0) << "in no file";
  EXPECT_DOUBLE_EQ(back.depth_min_m, 0.1);
  EXPECT_DOUBLE_EQ(back.time_per_frame_s, 0.75);
  EXPECT_EQ(back.notes, r.notes);
  EXPECT_EQ(back.data_notes, r.data_notes);
  ASSERT_TRUE(back.reconstruction.has_value());
  EXPECT_TRUE(std::isinf(back.reconstruction->mean.accuracy_m)) << "a null distance is +infinity";
  EXPECT_TRUE(std::isnan(back.reconstruction->mean.precision)) << "a null fraction is undefined";
  EXPECT_TRUE(back.reconstruction->options.mask_pred_to_gt);
  EXPECT_DOUBLE_EQ(back.reconstruction->sequences[0].metrics.fscore, 0.5);

  // A validation record keeps the metrics a curve needs; the inference summary MAE and RMSE.
  const MetricsRecord val = MetricsRecordFromJson(MetricsRecordToJson(r, MetricsLayout::kValidation), "log.jsonl");
  EXPECT_DOUBLE_EQ(val.depth.rel, r.depth.rel);
  EXPECT_EQ(val.frames, 7);
  EXPECT_EQ(val.distance_unit, "mm");
  EXPECT_EQ(MetricsRecordToJson(r, MetricsLayout::kInference), json::parse(R"({"mae_m": 0.125, "rmse_m": 0.25, "frames": 7})"));
}

TEST(MetricsRecord, FileErrorsNameTheFileAndTheField) {
  testing::TempDir dir;
  const MetricsRecord r = MakeMetricsRecord(SomeResult(), MetricOptions{});
  WriteMetricsRecord(dir / "metrics.json", r);
  EXPECT_EQ(ReadMetricsRecord(dir / "metrics.json").frames, 7);
  EXPECT_EQ(ReadTextFile(dir / "metrics.json").back(), '\n');

  const std::string missing = testing::ErrorMessageOf([&] { ReadMetricsRecord(dir / "none" / "metrics.json"); });
  EXPECT_NE(missing.find((dir / "none" / "metrics.json").string()), std::string::npos) << missing;
  testing::WriteFile(dir / "cut.json", R"({"method": "nearest", "mae": 0.1)");
  const std::string cut = testing::ErrorMessageOf([&] { ReadMetricsRecord(dir / "cut.json"); });
  EXPECT_NE(cut.find((dir / "cut.json").string() + ": not valid JSON"), std::string::npos) << cut;
  testing::WriteFile(dir / "list.json", "[1, 2]");
  const std::string list = testing::ErrorMessageOf([&] { ReadMetricsRecord(dir / "list.json"); });
  EXPECT_NE(list.find("list.json: not a metrics record"), std::string::npos) << list;
  testing::WriteFile(dir / "typed.json", R"({"method": "nearest", "rmse": "0.2"})");
  const std::string typed = testing::ErrorMessageOf([&] { ReadMetricsRecord(dir / "typed.json"); });
  EXPECT_NE(typed.find("typed.json: 'rmse' is string, expected a number"), std::string::npos) << typed;
  testing::WriteFile(dir / "nested.json", R"({"reconstruction": {"sequences": [{"time_s": true}]}})");
  const std::string nested = testing::ErrorMessageOf([&] { ReadMetricsRecord(dir / "nested.json"); });
  EXPECT_NE(nested.find("nested.json: reconstruction: sequences[0]: 'time_s' is boolean"), std::string::npos) << nested;
}

TEST(PerFrameCsv, RoundTripsTheRowsAndReadsTheColumnsByName) {
  testing::TempDir dir;
  EvaluationResult r = SomeResult();
  FrameResult f;
  f.sequence_id = "scene0707_00";
  f.frame_id = "000120";
  f.index = 3;
  f.fused = true;
  f.sparse_points = 500;
  f.metrics = {0.5, 0.75, 0.125, 0.25, 0.0625, 0.875, 0.0, 0.0, 3072};
  f.time_s = 0.25;
  r.per_frame = {f};
  const std::string csv = PerFrameCsv(r.per_frame);
  EXPECT_EQ(csv,
            "sequence,frame,index,fused,sparse_points,valid_pixels,mae,rmse,imae,irmse,rel,delta1,time_s\n"
            "scene0707_00,000120,3,1,500,3072,0.5,0.75,0.125,0.25,0.0625,0.875,0.25\n");
  AtomicWriteFile(dir / "per_frame.csv", csv);
  const std::vector<FrameResult> back = ReadPerFrameCsv(dir / "per_frame.csv");
  ASSERT_EQ(back.size(), 1u);
  EXPECT_EQ(back[0].frame_id, "000120") << "ids stay text";
  EXPECT_TRUE(back[0].fused);
  EXPECT_EQ(back[0].metrics.valid_pixels, 3072);
  EXPECT_DOUBLE_EQ(back[0].metrics.delta1, 0.875);
  EXPECT_EQ(PerFrameCsv(back), csv);

  // Columns in another order, the optional ones absent: read by name.
  testing::WriteFile(dir / "short.csv", "rmse,mae,valid_pixels,fused,index,frame,sequence\n0.3,0.1,0,0,1,7,s\n");
  const std::vector<FrameResult> rows = ReadPerFrameCsv(dir / "short.csv");
  ASSERT_EQ(rows.size(), 1u);
  EXPECT_DOUBLE_EQ(rows[0].metrics.mae, 0.1);
  EXPECT_EQ(rows[0].metrics.valid_pixels, 0);

  testing::WriteFile(dir / "no_mae.csv", "sequence,frame,index,fused,valid_pixels,rmse\ns,0,0,0,1,0.2\n");
  const std::string no_mae = testing::ErrorMessageOf([&] { ReadPerFrameCsv(dir / "no_mae.csv"); });
  EXPECT_NE(no_mae.find("no_mae.csv: no column 'mae'"), std::string::npos) << no_mae;
  testing::WriteFile(dir / "bad.csv", "sequence,frame,index,fused,valid_pixels,mae,rmse\ns,0,0,0,1,0.1,0.2\ns,1,1,0,1,x,0.2\n");
  const std::string bad = testing::ErrorMessageOf([&] { ReadPerFrameCsv(dir / "bad.csv"); });
  EXPECT_NE(bad.find("bad.csv: line 3: 'mae' is 'x', not a number"), std::string::npos) << bad;
  testing::WriteFile(dir / "ragged.csv", "sequence,frame,index,fused,valid_pixels,mae,rmse\ns,0,0,0,1,0.1\n");
  const std::string ragged = testing::ErrorMessageOf([&] { ReadPerFrameCsv(dir / "ragged.csv"); });
  EXPECT_NE(ragged.find("ragged.csv: line 2 has 6 fields, the header 7"), std::string::npos) << ragged;
  const std::string missing = testing::ErrorMessageOf([&] { ReadPerFrameCsv(dir / "none.csv"); });
  EXPECT_NE(missing.find("none.csv"), std::string::npos) << missing;
}

TEST(MetricKey, NamesEveryMetricAsTheFilesDo) {
  EXPECT_STREQ(MetricKey(DepthMetric::kMae), "mae");
  EXPECT_STREQ(MetricKey(DepthMetric::kIrmse), "irmse");
  EXPECT_STREQ(MetricKey(DepthMetric::kDelta3), "delta3");
}

}  // namespace
}  // namespace rayfusion
