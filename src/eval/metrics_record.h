// One evaluation's metrics as every tool writes and reads them: `rayfusion eval` (OUTPUT/metrics.json and
// OUTPUT/per_frame.csv), the trainer's validation (the "val" records of RUN/log.jsonl), `rayfusion infer`
// (the metrics block of summary.json) and `rayfusion report` (which reads the files of this build and of
// older ones). The key of each metric in every file, and every file's layout, is defined here only.
//
// metrics.json (MetricsLayout::kEvaluation), one object:
//   method                                    model name, "<model> (single-view)" or baseline name
//   mae, rmse, imae, irmse, rel, delta1..3    per-image metrics averaged over the scored frames
//   frames                                    frames with valid GT that were scored
//   units {mae, rmse, imae, irmse}            "m" / "1/m" or "mm" / "1/km" (eval.units; rel, delta: fractions)
//   eval_range_m [min, max]                   GT in (min, max] metres is scored (eval.depth_min_m / max_m)
//   distance_bands [{range_m, mae, rmse, imae, irmse, rel, delta1, frames, valid_pixels}]
//                                             the metrics per band of eval.distance_bands_m (absent without)
//   time_per_frame_s                          mean model (or baseline) time per frame, seconds
//   peak_rss_mib                              the process's peak resident memory, MiB
//   notes, data_notes                         frames run single-view and why; frames the reader left out
//   reconstruction                            with eval.reconstruction.enabled only (ReconstructionRecord)
// A log.jsonl "val" record (MetricsLayout::kValidation): mae, rmse, imae, irmse, rel, delta1, frames and
// units as one string "m, 1/m" (distance, inverse); the trainer adds type, step, epoch, seconds, weights.
// per_frame.csv: sequence,frame,index,fused,sparse_points,valid_pixels,mae,rmse,imae,irmse,rel,delta1,time_s
// (one row per evaluated frame; valid_pixels = 0: no GT in range, not scored).
#pragma once

#include <nlohmann/json.hpp>

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "eval/depth_metrics.h"
#include "eval/sequence_evaluator.h"
#include "eval/tsdf_reconstruction.h"

namespace rayfusion {

// (DepthMetric and its fields: eval/depth_metrics.h.)
// "mae", "rmse", "imae", "irmse", "rel", "delta1", "delta2", "delta3": the metric's key in every file above
// and the column name of every table made from them (the report's CSV files included).
const char* MetricKey(DepthMetric metric);

// The 3D reconstruction block of metrics.json. Distances in metres, precision / recall / F as fractions;
// a distance that is infinite (nothing reconstructed) or undefined is written as null and read back as
// +infinity, an undefined fraction as NaN.
struct ReconstructionRecord {
  ReconstructionMetrics mean;                    // over the scored sequences
  int64_t sequences_scored = 0;
  std::vector<SequenceReconstruction> sequences;  // mesh paths relative to the eval folder
  TsdfOptions options;                           // the fusion and comparison settings used
  std::string open3d_version;
  double time_s = 0.0;                           // all sequences' integration, extraction and comparison
};

struct MetricsRecord {
  std::string method;                 // empty: the file names none
  DepthMetrics depth;                 // the mean over frames (valid_pixels is in no file: 0 when read)
  int64_t frames = 0;
  std::string distance_unit;          // of mae / rmse: "m" or "mm"; empty: the file states none
  std::string inverse_unit;           // of imae / irmse: "1/m" or "1/km"; empty: the file states none
  double depth_min_m = 0.0, depth_max_m = 0.0;  // the evaluated GT range
  std::vector<DistanceBandMetrics> bands;        // eval.distance_bands_m; empty: none
  double time_per_frame_s = 0.0;
  double peak_rss_mib = 0.0;
  std::vector<std::string> notes;       // from the evaluation (e.g. frames that fell back to single-view)
  std::vector<std::string> data_notes;  // from the dataset reader (frames it left out, and why)
  std::optional<ReconstructionRecord> reconstruction;
};

// The record of an evaluation: its method, mean metrics, frames, time and notes, the units and range of
// `metric`, and this process's peak memory so far.
MetricsRecord MakeMetricsRecord(const EvaluationResult& result, const MetricOptions& metric);

// The reconstruction block of the sequences SequenceReconstructions::Finish returned; mesh paths are made
// relative to `eval_dir`.
ReconstructionRecord MakeReconstructionRecord(const std::vector<SequenceReconstruction>& sequences,
                                              const TsdfOptions& options, const std::filesystem::path& eval_dir);

enum class MetricsLayout {
  kEvaluation,  // metrics.json of `rayfusion eval`
  kValidation,  // the metric fields of a log.jsonl "val" record
  kInference,   // the "metrics_against_gt" block of `rayfusion infer`'s summary.json: mae_m, rmse_m, frames
};

// The one writer of the record.
nlohmann::json MetricsRecordToJson(const MetricsRecord& record, MetricsLayout layout);

// The one reader: metrics.json and log.jsonl "val" records alike, of this build or older ones (units as an
// object or as the "distance, inverse" string; missing fields keep their defaults). Throws naming `source`
// when `j` is not an object or a field has the wrong type.
MetricsRecord MetricsRecordFromJson(const nlohmann::json& j, const std::string& source);
// Whether `j` holds depth metrics (a log.jsonl record of another type holds none).
bool HasDepthMetrics(const nlohmann::json& j);

// metrics.json: written atomically, read with errors naming the file (missing, not JSON, not a record).
void WriteMetricsRecord(const std::filesystem::path& path, const MetricsRecord& record);
MetricsRecord ReadMetricsRecord(const std::filesystem::path& path);

// per_frame.csv of `frames`.
std::string PerFrameCsv(const std::vector<FrameResult>& frames);
// Its rows back (sequence, frame, index, fused, valid_pixels, mae and rmse must be there; the other
// columns are read when present). Throws naming the file and line on a missing column, a row of another
// length or a field that is not a number.
std::vector<FrameResult> ReadPerFrameCsv(const std::filesystem::path& path);

}  // namespace rayfusion
