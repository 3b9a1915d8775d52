#include "data/scannet_reader.h"

#include <opencv2/imgproc.hpp>
#include <spdlog/spdlog.h>

#include <map>

#include "core/config.h"
#include "core/error.h"
#include "core/file_util.h"
#include "data/reader_io.h"

namespace rayfusion {

namespace fs = std::filesystem;

namespace {
constexpr double kScanNetDepthUnitsPerMetre = 1000.0;  // uint16 millimetres
}

ScanNetReader::ScanNetReader(const Config& cfg, Split split) {
  const ReaderOptions opt = ReaderOptions::FromConfig(cfg, split);
  RAYFUSION_CHECK(fs::is_directory(opt.root), opt.root.string(), ": ScanNet root does not exist (data.root)");
  const fs::path scans = opt.root / "scans";
  RAYFUSION_CHECK(fs::is_directory(scans), scans.string(),
                  ": folder does not exist; a ScanNet root holds scans/<scene>/{color,depth,pose,intrinsic} (data.root=",
                  opt.root.string(), ")");

  std::vector<std::string> available;
  for (const fs::path& dir : ListDirectories(scans)) available.push_back(dir.filename().string());
  std::vector<std::string> scene_ids =
      SequencesOfSplit(opt, available, "scannet", "scene", scans, [&](const std::string& id) {
        return fs::is_directory(scans / id) ? std::string() : StrCat((scans / id).string(), " does not exist");
      }, &notes_);
  if (opt.max_sequences > 0 && static_cast<int64_t>(scene_ids.size()) > opt.max_sequences)
    scene_ids.resize(static_cast<size_t>(opt.max_sequences));

  for (const std::string& id : scene_ids) {
    Scene scene;
    scene.info.id = id;
    scene.dir = scans / id;
    const std::vector<fs::path> depths = ListFiles(scene.dir / "depth", {".png"});
    RAYFUSION_CHECK(!depths.empty(), (scene.dir / "depth").string(), ": no depth pngs");
    const std::vector<fs::path> colors = ListFiles(scene.dir / "color", {".jpg", ".jpeg", ".png"});
    const std::vector<fs::path> pose_files = ListFiles(scene.dir / "pose", {".txt"});
    std::map<std::string, std::string> color_ext;  // stem -> extension as written
    for (const fs::path& c : colors) color_ext.emplace(c.stem().string(), c.extension().string());
    scene.K_depth = Intrinsics::FromFile((scene.dir / "intrinsic" / "intrinsic_depth.txt").string());

    // The frames are every stem of depth/, color/ and pose/ (SensReader writes all three per frame), so
    // that a frame missing one of them is skipped with a note naming the file instead of never existing.
    const std::vector<std::string> stems = UnionOfStems({depths, colors, pose_files});
    std::vector<Pose> poses(stems.size());
    const FrameSelection sel = SelectFrames(static_cast<int64_t>(stems.size()), opt, [&](int64_t i) {
      const std::string& stem = stems[static_cast<size_t>(i)];
      const std::string no_depth = WhyMissing(scene.dir / "depth" / (stem + ".png"), "depth image");
      if (!no_depth.empty()) return no_depth;
      if (!color_ext.count(stem))
        return StrCat((scene.dir / "color" / (stem + ".jpg")).string(), ": colour image does not exist (nor ", stem,
                      ".jpeg or ", stem, ".png)");
      return ReadFramePose(scene.dir / "pose" / (stem + ".txt"), &poses[static_cast<size_t>(i)]);
    });
    for (int64_t i : sel.kept) {
      const std::string& stem = stems[static_cast<size_t>(i)];
      scene.frames.push_back(FrameEntry{stem, color_ext.at(stem), poses[static_cast<size_t>(i)]});
    }
    if (!ReportSequenceSelection("scannet", StrCat("scene ", id), sel, &notes_)) continue;
    scene.depth_size = ReadPngSize(scene.dir / "depth" / (scene.frames.front().id + ".png"));
    scene.info.num_frames = static_cast<int64_t>(scene.frames.size());
    scenes_.push_back(std::move(scene));
  }
  RAYFUSION_CHECK(!scenes_.empty(), opt.root.string(), ": no ScanNet scene with usable frames for split ",
                  SplitName(split), " (", opt.split_key, "=", opt.split_name, ")", WhatWasLeftOut(notes_));
}

const SequenceInfo& ScanNetReader::Sequence(int64_t sequence) const {
  return CheckedAt(scenes_, sequence, "scannet", "sequence").info;
}

Frame ScanNetReader::LoadFrame(int64_t sequence, int64_t frame) const {
  const Scene& scene = CheckedAt(scenes_, sequence, "scannet", "sequence");
  const FrameEntry& entry = CheckedAt(scene.frames, frame, "scannet", "frame", " in scene " + scene.info.id);
  const fs::path depth_path = scene.dir / "depth" / (entry.id + ".png");
  const fs::path color_path = scene.dir / "color" / (entry.id + entry.color_ext);

  const cv::Mat raw_depth = ReadDepthImage(depth_path);
  RAYFUSION_CHECK(raw_depth.type() == CV_16UC1, depth_path.string(), ": ScanNet depth must be uint16 millimetres");
  // The scene's size is its first frame's: name that file too, since either may be the odd one.
  RAYFUSION_CHECK(raw_depth.size() == scene.depth_size, depth_path.string(), " is ", raw_depth.cols, "x", raw_depth.rows,
                  " but the scene's depth (and intrinsic_depth.txt) is ", scene.depth_size.width, "x",
                  scene.depth_size.height, " (the size of ", (scene.dir / "depth" / (scene.frames.front().id + ".png")).string(),
                  ")");
  Frame f;
  f.sequence_id = scene.info.id;
  f.frame_id = entry.id;
  f.index = frame;
  raw_depth.convertTo(f.gt_depth_m, CV_32F, 1.0 / kScanNetDepthUnitsPerMetre);
  const cv::Mat rgb = ReadRgbImage(color_path);
  if (rgb.size() == scene.depth_size) {
    f.rgb = rgb;
  } else {
    cv::resize(rgb, f.rgb, scene.depth_size, 0, 0, cv::INTER_AREA);
  }
  f.sparse_depth_m = cv::Mat::zeros(scene.depth_size, CV_32F);
  f.K = scene.K_depth;
  f.cam_to_world = entry.cam_to_world;
  f.has_pose = true;
  return f;
}

}  // namespace rayfusion
