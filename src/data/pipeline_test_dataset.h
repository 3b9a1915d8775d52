// Test support for the pipeline tests: a small SequenceDataset that reads the synthetic generator's
// files (ScanNet export layout: colour jpg, uint16 mm depth png, 4x4 pose and intrinsics text) with
// cv::imread, Pose::FromFile and Intrinsics::FromFile. A real reader of real files, used until the
// project's scannet reader is available to these tests; it is not part of the library.
#pragma once

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <filesystem>
#include <string>
#include <vector>

#include "core/error.h"
#include "core/file_util.h"
#include "data/sequence_dataset.h"
#include "data/synthetic_generator.h"

namespace rayfusion::testing {

class GeneratedFilesDataset : public SequenceDataset {
 public:
  // `split_file` e.g. "scannetv2_train.txt" under `root`.
  GeneratedFilesDataset(std::filesystem::path root, const std::string& split_file) : root_(std::move(root)) {
    for (const std::string& id : ReadLines(root_ / split_file)) {
      SequenceInfo info;
      info.id = id;
      for (const auto& entry : std::filesystem::directory_iterator(root_ / "scans" / id / "color"))
        if (entry.path().extension() == ".jpg") ++info.num_frames;
      sequences_.push_back(info);
    }
  }
  std::string Name() const override { return "generated files at " + root_.string(); }
  int64_t NumSequences() const override { return static_cast<int64_t>(sequences_.size()); }
  const SequenceInfo& Sequence(int64_t sequence) const override { return sequences_.at(sequence); }
  Frame LoadFrame(int64_t sequence, int64_t frame) const override {
    const SequenceInfo& info = sequences_.at(sequence);
    const std::filesystem::path dir = root_ / "scans" / info.id;
    const std::string stem = std::to_string(frame);
    Frame f;
    f.sequence_id = info.id;
    f.frame_id = stem;
    f.index = frame;
    const std::string color_path = (dir / "color" / (stem + ".jpg")).string();
    cv::Mat bgr = cv::imread(color_path, cv::IMREAD_COLOR);
    RAYFUSION_CHECK(!bgr.empty(), color_path, ": missing or not a readable image");
    cv::cvtColor(bgr, f.rgb, cv::COLOR_BGR2RGB);
    const std::string depth_path = (dir / "depth" / (stem + ".png")).string();
    cv::Mat depth_mm = cv::imread(depth_path, cv::IMREAD_UNCHANGED);
    RAYFUSION_CHECK(!depth_mm.empty() && depth_mm.type() == CV_16U, depth_path,
                    ": missing, unreadable or not a uint16 depth png");
    depth_mm.convertTo(f.gt_depth_m, CV_32F, 1.0 / 1000.0);
    f.sparse_depth_m = cv::Mat::zeros(f.gt_depth_m.size(), CV_32F);
    f.K = Intrinsics::FromFile((dir / "intrinsic" / "intrinsic_depth.txt").string());
    f.cam_to_world = Pose::FromFile((dir / "pose" / (stem + ".txt")).string());
    return f;
  }

 private:
  std::filesystem::path root_;
  std::vector<SequenceInfo> sequences_;
};

// Small, fast generator options for tests.
inline SyntheticOptions SmallSyntheticOptions(int64_t train, int64_t frames, int width_px = 64, int height_px = 48) {
  SyntheticOptions o;
  o.num_train_sequences = train;
  o.num_val_sequences = 0;
  o.num_test_sequences = 1;
  o.frames_per_sequence = frames;
  o.width_px = width_px;
  o.height_px = height_px;
  o.step_m = 0.08;
  return o;
}

}  // namespace rayfusion::testing
