// `rayfusion report`: gathers the metrics.json of several `rayfusion eval` runs into one table
// (markdown and JSON), the form the demo and the README use.
#include <algorithm>
#include <filesystem>
#include <iomanip>
#include <map>
#include <iostream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "cli/command.h"
#include "core/error.h"
#include "core/file_util.h"
#include "eval/report_figures.h"

namespace rayfusion::cli {

namespace fs = std::filesystem;

std::string MetricsTableMarkdown(const std::vector<nlohmann::json>& rows) {
  std::ostringstream md;
  std::string du = "?", iu = "?";
  if (!rows.empty() && rows[0].contains("units")) {
    du = rows[0]["units"].value("mae", "?");
    iu = rows[0]["units"].value("imae", "?");
  }
  md << "| method | MAE (" << du << ") | RMSE (" << du << ") | iMAE (" << iu << ") | iRMSE (" << iu
     << ") | REL | delta<1.25 | frames | s/frame |\n|---|---|---|---|---|---|---|---|---|\n";
  md << std::fixed;
  for (const auto& r : rows) {
    md << "| " << r.value("method", "?") << std::setprecision(4) << " | " << r.value("mae", 0.0) << " | "
       << r.value("rmse", 0.0) << " | " << r.value("imae", 0.0) << " | " << r.value("irmse", 0.0) << " | "
       << r.value("rel", 0.0) << " | " << r.value("delta1", 0.0) << " | " << r.value("frames", 0) << " | "
       << std::setprecision(3) << r.value("time_per_frame_s", 0.0) << " |\n";
  }
  return md.str();
}

std::vector<std::string> ReportFindings(const std::vector<nlohmann::json>& rows) {
  const std::string suffix = " (single-view)";
  auto mae = [](const nlohmann::json& r) { return r.value("mae", 0.0); };
  auto method = [](const nlohmann::json& r) { return r.value("method", std::string("?")); };
  const std::string units = rows.empty() || !rows[0].contains("units") ? "" : " " + rows[0]["units"].value("mae", "");
  // "SUBJECT beats OBJECT: MAE a against b m", or "does not beat".
  auto compare = [&](const std::string& subject, const std::string& object, double a, double b) {
    std::ostringstream o;
    o << std::fixed << std::setprecision(4) << subject << (a < b ? " beats " : " does not beat ") << object << ": MAE " << a
      << " against " << b << units;
    return o.str();
  };
  // Models come in pairs, "NAME (single-view)" and "NAME"; every other row is an interpolation baseline.
  auto single_view_of = [&](const std::string& m) {  // NAME for "NAME (single-view)", else ""
    const bool single = m.size() > suffix.size() && m.compare(m.size() - suffix.size(), suffix.size(), suffix) == 0;
    return single ? m.substr(0, m.size() - suffix.size()) : std::string();
  };
  std::map<std::string, const nlohmann::json*> single_by_model;
  for (const auto& r : rows)
    if (const std::string model = single_view_of(method(r)); !model.empty()) single_by_model[model] = &r;
  std::vector<const nlohmann::json*> singles, fused, baselines;
  std::vector<std::string> findings;
  for (const auto& r : rows) {
    const std::string m = method(r);
    const auto single = single_by_model.find(m);
    if (!single_view_of(m).empty()) {
      singles.push_back(&r);
    } else if (single == single_by_model.end()) {
      baselines.push_back(&r);
    } else {
      fused.push_back(&r);
      findings.push_back(compare("fusion", "single-view (" + m + ")", mae(r), mae(*single->second)));
    }
  }
  if (!baselines.empty()) {
    const nlohmann::json* best = *std::min_element(baselines.begin(), baselines.end(), [&](auto* a, auto* b) {
      return mae(*a) < mae(*b);
    });
    const std::string object = "the best interpolation baseline (" + method(*best) + ")";
    for (const auto* group : {&singles, &fused})
      for (const nlohmann::json* r : *group) findings.push_back(compare(method(*r), object, mae(*r), mae(*best)));
  }
  return findings;
}

void AddReportCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand("report", "Gather metrics.json of several eval folders into one markdown/JSON table");
  auto runs = std::make_shared<std::vector<std::string>>();
  auto output = std::make_shared<std::string>();
  cmd->add_option("runs", *runs, "eval output folders (each with metrics.json)")->required();
  auto training_log = std::make_shared<std::string>();
  auto images = std::make_shared<std::vector<std::string>>();
  cmd->add_option("-o,--output", *output, "folder for table.md, table.json and figures (printed only when omitted)");
  cmd->add_option("--training-log", *training_log, "a run's log.jsonl: plots training_curves.png into the output folder");
  cmd->add_option("--images", *images, "eval image folders (--save-images) to compose side by side, one column each");
  cmd->callback([runs, output, training_log, images]() {
    std::vector<nlohmann::json> rows;
    for (const auto& dir : *runs) {
      const fs::path path = fs::path(dir) / "metrics.json";
      try {
        rows.push_back(nlohmann::json::parse(ReadTextFile(path)));
      } catch (const nlohmann::json::exception& e) {
        Fail(path.string(), ": not valid JSON: ", e.what());
      }
    }
    std::string md = MetricsTableMarkdown(rows);
    const std::vector<std::string> findings = ReportFindings(rows);
    if (!findings.empty()) {
      md += "\n";
      for (const std::string& f : findings) md += "- " + f + "\n";
    }
    std::cout << md;
    if (!output->empty()) {
      EnsureDirectory(*output);
      AtomicWriteFile(fs::path(*output) / "table.md", md);
      AtomicWriteFile(fs::path(*output) / "table.json", nlohmann::json(rows).dump(2) + "\n");
      if (!training_log->empty()) PlotTrainingCurves(*training_log, (fs::path(*output) / "training_curves.png").string());
      if (!images->empty()) {
        std::vector<std::string> labels;
        for (const auto& dir : *images) labels.push_back(fs::path(dir).parent_path().filename().string());
        for (const auto& f : ComposeSideBySide(*images, labels, *output, 3)) std::cout << "wrote " << f << "\n";
      }
      std::cout << "report: " << *output << "/table.md\n";
    } else {
      RAYFUSION_CHECK(training_log->empty() && images->empty(), "rayfusion report: --training-log and --images need --output");
    }
  });
}

}  // namespace rayfusion::cli
