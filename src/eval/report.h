// `rayfusion report`: one metrics table over several `rayfusion eval` folders, the data of its figures
// written beside it as CSV / JSON, and the figures drawn from that data by scripts/plot_report.py with
// matplotlib (Debian's python3-matplotlib). The figures are optional: without Python or matplotlib the
// report says so in one line and keeps its tables and data files.
//
// Files in the report folder:
//   table.md, table.json     the metrics record of every eval folder (eval/metrics_record.h; table.json: as
//                            metrics.json writes them), findings under the table
//   per_frame_mae.csv        method,sequence,frame,index,fused,mae,rmse: every scored frame of every folder
//                            that has per_frame.csv, in the eval's units (metrics.json "units")
//   training_loss.csv        step,elapsed_s,loss,lr from the train records of --training-log; elapsed_s is
//                            training wall-clock time, summed over resumed runs (each process restarts at 0)
//   validation.csv           step,mae,rmse,frames from its val records
//   report_data.json         what the plot script reads: the files above, units, the map frames (absolute
//                            paths of the .npy maps that `rayfusion eval --save-images` writes) and the
//                            name of every figure to draw
//   training_curves.png, metrics.png, per_frame_mae.png, maps_<stem>.png   the figures (plot_report.log: its output)
#pragma once

#include <string>
#include <vector>

#include "eval/metrics_record.h"

namespace rayfusion {

// metrics.json of each folder, in order; throws naming the file when it is missing, not JSON or not a
// metrics record.
std::vector<MetricsRecord> ReadEvalMetrics(const std::vector<std::string>& eval_dirs);

// The markdown table of `rows`, units from the first row.
std::string MetricsTableMarkdown(const std::vector<MetricsRecord>& rows);

// Whether fusion beats single-view ("NAME" against "NAME (single-view)") and each model the best
// interpolation baseline (every other row), in MAE: one sentence each.
std::vector<std::string> ReportFindings(const std::vector<MetricsRecord>& rows);

// MAE and iMAE per distance band (eval.distance_bands_m), one row per record, bands of the first record that
// has any; "" when none has bands.
std::string DistanceBandsMarkdown(const std::vector<MetricsRecord>& rows);

// The table, the band table when there are bands, then the findings as a list: what table.md holds and
// the command prints.
std::string ReportMarkdown(const std::vector<MetricsRecord>& rows);

struct TrainingCurves {
  struct TrainPoint {
    int64_t step = 0;
    double elapsed_s = 0.0;  // wall-clock training time, cumulative over resumes
    double loss = 0.0;       // total loss (summed over the clip's frames)
    double lr = 0.0;
  };
  struct ValPoint {
    int64_t step = 0;
    double mae = 0.0, rmse = 0.0;
    int64_t frames = 0;
  };
  std::vector<TrainPoint> train;
  std::vector<ValPoint> val;
  std::string val_unit = "m";  // distance unit of the val MAE / RMSE
};

// The train and val records of a run's log.jsonl (lines cut by a crash are skipped). Throws naming the
// file when it is missing or holds neither kind of record.
TrainingCurves ReadTrainingCurves(const std::string& log_jsonl_path);

struct ReportOptions {
  std::vector<std::string> eval_dirs;   // each with metrics.json, optionally per_frame.csv and images/
  std::string training_log;             // a run's log.jsonl; empty = no training curves
  // Eval image folders (--save-images) whose maps are drawn, one row per folder; empty = the images/
  // folder of every eval folder that has one.
  std::vector<std::string> image_dirs;
  int max_map_frames = 3;               // maps_<stem>.png for at most this many frames
};

struct ReportData {
  std::vector<std::string> files;     // data files written (paths)
  std::vector<std::string> messages;  // for the user: inputs that could not be used, and why
};

// Writes table.md, table.json, the CSV files and report_data.json into `output_dir` (created).
ReportData WriteReportData(const ReportOptions& options, const std::vector<MetricsRecord>& rows,
                           const std::string& output_dir);

// The interpreter the report runs: $RAYFUSION_PYTHON, else /usr/bin/python3 (Debian's, which has
// python3-matplotlib; a virtual environment's python may not).
std::string DefaultPythonInterpreter();
// scripts/plot_report.py: $RAYFUSION_PLOT_SCRIPT, else next to the binary (<bin>/../scripts/), else in the
// source tree this was built from.
std::string DefaultPlotScript();

// Why figures cannot be drawn with `python` ("" when they can): the interpreter is missing, or has no
// matplotlib. Runs the interpreter once.
std::string PlottingUnavailableReason(const std::string& python);

struct FigureResult {
  bool drawn = false;
  std::vector<std::string> figures;  // png files written
  std::string skipped_reason;        // when not drawn: one line naming what is missing and how to get it
};

// Runs `python plot_script output_dir` on the report_data.json that WriteReportData wrote. A missing
// interpreter, matplotlib or script is not an error (drawn = false and the reason); the script failing
// otherwise is, naming its log file and quoting its last lines.
FigureResult DrawReportFigures(const std::string& output_dir, const std::string& python, const std::string& plot_script);

}  // namespace rayfusion
