#include "eval/report_figures.h"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <filesystem>
#include <nlohmann/json.hpp>

#include "core/error.h"
#include "core/file_util.h"
#include "eval/depth_visualization.h"

namespace rayfusion {

namespace fs = std::filesystem;

namespace {

struct Series {
  std::vector<double> x, y;
};

void DrawPanel(cv::Mat& canvas, const cv::Rect& box, const Series& s, const std::string& title, const cv::Scalar& color) {
  cv::rectangle(canvas, box, cv::Scalar(0, 0, 0), 1);
  cv::putText(canvas, title, {box.x + 5, box.y - 8}, cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  if (s.x.empty()) {
    cv::putText(canvas, "no records", {box.x + 20, box.y + box.height / 2}, cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(0, 0, 0), 1);
    return;
  }
  const auto [xmin_it, xmax_it] = std::minmax_element(s.x.begin(), s.x.end());
  const auto [ymin_it, ymax_it] = std::minmax_element(s.y.begin(), s.y.end());
  const double xmin = *xmin_it, xmax = std::max(*xmax_it, xmin + 1), ymin = std::min(0.0, *ymin_it);
  const double ymax = std::max(*ymax_it, ymin + 1e-9) * 1.05;
  auto map = [&](double x, double y) {
    return cv::Point(box.x + static_cast<int>((x - xmin) / (xmax - xmin) * box.width),
                     box.y + box.height - static_cast<int>((y - ymin) / (ymax - ymin) * box.height));
  };
  for (size_t i = 1; i < s.x.size(); ++i) cv::line(canvas, map(s.x[i - 1], s.y[i - 1]), map(s.x[i], s.y[i]), color, 2, cv::LINE_AA);
  if (s.x.size() == 1) cv::circle(canvas, map(s.x[0], s.y[0]), 3, color, -1);
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.4g", ymax);
  cv::putText(canvas, buf, {box.x + 3, box.y + 14}, cv::FONT_HERSHEY_SIMPLEX, 0.4, cv::Scalar(80, 80, 80), 1);
  std::snprintf(buf, sizeof(buf), "%.4g", ymin);
  cv::putText(canvas, buf, {box.x + 3, box.y + box.height - 4}, cv::FONT_HERSHEY_SIMPLEX, 0.4, cv::Scalar(80, 80, 80), 1);
  std::snprintf(buf, sizeof(buf), "step %.0f", xmax);
  cv::putText(canvas, buf, {box.x + box.width - 80, box.y + box.height + 16}, cv::FONT_HERSHEY_SIMPLEX, 0.4, cv::Scalar(80, 80, 80), 1);
  std::snprintf(buf, sizeof(buf), "last %.4g", s.y.back());
  cv::putText(canvas, buf, {box.x + box.width - 110, box.y + 14}, cv::FONT_HERSHEY_SIMPLEX, 0.45, color, 1, cv::LINE_AA);
}

void Label(cv::Mat& image, const std::string& text) {
  cv::rectangle(image, {0, 0, image.cols, 18}, cv::Scalar(255, 255, 255), -1);
  cv::putText(image, text, {4, 13}, cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
}

}  // namespace

void PlotTrainingCurves(const std::string& log_jsonl_path, const std::string& png_path) {
  Series loss, mae;
  for (const auto& line : ReadLines(log_jsonl_path)) {
    nlohmann::json r;
    try {
      r = nlohmann::json::parse(line);
    } catch (const nlohmann::json::exception&) {
      continue;  // a line cut by a crash
    }
    const std::string type = r.value("type", "");
    if (type == "train" && r.contains("loss")) {
      loss.x.push_back(r.value("step", 0.0));
      loss.y.push_back(r.value("loss", 0.0));
    } else if (type == "val" && r.contains("mae")) {
      mae.x.push_back(r.value("step", 0.0));
      mae.y.push_back(r.value("mae", 0.0));
    }
  }
  RAYFUSION_CHECK(!loss.x.empty() || !mae.x.empty(), log_jsonl_path, ": no training or validation records to plot");
  cv::Mat canvas(320, 900, CV_8UC3, cv::Scalar(255, 255, 255));
  DrawPanel(canvas, {40, 40, 380, 240}, loss, "training loss (sum over the clip)", cv::Scalar(200, 80, 0));
  DrawPanel(canvas, {480, 40, 380, 240}, mae, "validation MAE", cv::Scalar(0, 0, 200));
  WriteImageAtomic(png_path, canvas);
}

std::vector<std::string> ComposeSideBySide(const std::vector<std::string>& image_dirs, const std::vector<std::string>& labels,
                                           const std::string& output_dir, int max_frames) {
  RAYFUSION_CHECK(!image_dirs.empty() && image_dirs.size() == labels.size(), "ComposeSideBySide: one label per folder");
  std::vector<std::string> stems;
  RAYFUSION_CHECK(fs::is_directory(image_dirs[0]), image_dirs[0], ": image folder does not exist");
  for (const auto& entry : fs::directory_iterator(image_dirs[0])) {
    const std::string name = entry.path().filename().string();
    const std::string suffix = "_depth.png";
    if (name.size() > suffix.size() && name.compare(name.size() - suffix.size(), suffix.size(), suffix) == 0)
      stems.push_back(name.substr(0, name.size() - suffix.size()));
  }
  std::sort(stems.begin(), stems.end());
  std::vector<std::string> written;
  for (const auto& stem : stems) {
    if (static_cast<int>(written.size()) >= max_frames) break;
    cv::Mat gt = cv::imread((fs::path(image_dirs[0]) / (stem + "_gt.png")).string());
    if (gt.empty()) continue;
    std::vector<cv::Mat> top{gt.clone()}, bottom{cv::Mat(gt.size(), gt.type(), cv::Scalar(255, 255, 255))};
    Label(top[0], "ground truth");
    Label(bottom[0], "error: |pred - gt|");
    bool complete = true;
    for (size_t i = 0; i < image_dirs.size(); ++i) {
      cv::Mat depth = cv::imread((fs::path(image_dirs[i]) / (stem + "_depth.png")).string());
      cv::Mat error = cv::imread((fs::path(image_dirs[i]) / (stem + "_error.png")).string());
      if (depth.empty() || error.empty() || depth.size() != gt.size()) {
        complete = false;
        break;
      }
      Label(depth, labels[i]);
      Label(error, labels[i] + " error");
      top.push_back(depth);
      bottom.push_back(error);
    }
    if (!complete) continue;
    cv::Mat row1, row2, panel;
    cv::hconcat(top, row1);
    cv::hconcat(bottom, row2);
    cv::vconcat(row1, row2, panel);
    const std::string path = (fs::path(output_dir) / ("frame_" + stem + ".png")).string();
    WriteImageAtomic(path, panel);
    written.push_back(path);
  }
  return written;
}

}  // namespace rayfusion
