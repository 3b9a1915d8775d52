// `rayfusion report`: gathers the metrics.json of several `rayfusion eval` runs into one table
// (markdown and JSON), writes the data of its figures (CSV / JSON) and draws them with matplotlib
// through scripts/plot_report.py (eval/report.h says what each file holds).
#include <iostream>
#include <memory>

#include "cli/command.h"
#include "core/error.h"
#include "eval/report.h"

namespace rayfusion::cli {

void AddReportCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand("report", "Gather metrics.json of several eval folders into one table, with matplotlib figures");
  auto options = std::make_shared<ReportOptions>();
  auto output = std::make_shared<std::string>();
  auto python = std::make_shared<std::string>();
  cmd->add_option("runs", options->eval_dirs, "eval output folders (each with metrics.json)")->required();
  cmd->add_option("-o,--output", *output,
                  "folder for table.md, table.json, the figures and their data (printed only when omitted)");
  cmd->add_option("--training-log", options->training_log, "a run's log.jsonl: training and validation curves");
  cmd->add_option("--images", options->image_dirs,
                  "eval image folders (--save-images) whose depth / error / confidence maps are drawn, one row each "
                  "(default: the images/ folder of every eval folder that has one)");
  cmd->add_option("--map-frames", options->max_map_frames, "draw the maps of at most this many frames (default 3)")
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--python", *python,
                  "Python interpreter with matplotlib that draws the figures (default: $RAYFUSION_PYTHON, else "
                  "/usr/bin/python3); without one the tables are still written");
  cmd->callback([options, output, python]() {
    const std::vector<MetricsRecord> rows = ReadEvalMetrics(options->eval_dirs);
    std::cout << ReportMarkdown(rows);
    if (output->empty()) {
      RAYFUSION_CHECK(options->training_log.empty() && options->image_dirs.empty(),
                      "rayfusion report: --training-log and --images need --output");
      return;
    }
    const ReportData data = WriteReportData(*options, rows, *output);
    for (const auto& message : data.messages) std::cout << message << "\n";
    const std::string interpreter = python->empty() ? DefaultPythonInterpreter() : *python;
    const FigureResult figures = DrawReportFigures(*output, interpreter, DefaultPlotScript());
    if (figures.drawn) {
      for (const auto& f : figures.figures) std::cout << "wrote " << f << "\n";
    } else {
      std::cout << "report: figures not drawn: " << figures.skipped_reason << "; the tables and the figures' data are written\n";
    }
    std::cout << "report: " << *output << "/table.md\n";
  });
}

}  // namespace rayfusion::cli
