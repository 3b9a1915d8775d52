#include "data/scannet_reader.h"

#include <opencv2/imgproc.hpp>

#include <map>

#include "core/config.h"
#include "core/error.h"
#include "data/reader_io.h"

namespace rayfusion {

namespace fs = std::filesystem;

namespace {

constexpr double kScanNetDepthUnitsPerMetre = 1000.0;  // uint16 millimetres

// Lists scene `id` (the folder `dir`) into `index`.
void ListScene(const fs::path& dir, const std::string& id, DatasetIndex* index) {
  IndexedSequence scene;
  scene.info.id = id;
  scene.gt_units_per_metre = kScanNetDepthUnitsPerMetre;
  const std::vector<fs::path> depths = ListFiles(dir / "depth", {".png"});
  RAYFUSION_CHECK(!depths.empty(), (dir / "depth").string(), ": no depth pngs");
  const std::vector<fs::path> colors = ListFiles(dir / "color", {".jpg", ".jpeg", ".png"});
  const std::vector<fs::path> pose_files = ListFiles(dir / "pose", {".txt"});
  std::map<std::string, std::string> color_ext;  // stem -> extension as written
  for (const fs::path& c : colors) color_ext.emplace(c.stem().string(), c.extension().string());
  const Intrinsics K_depth = Intrinsics::FromFile((dir / "intrinsic" / "intrinsic_depth.txt").string());

  // The frames are every stem of depth/, color/ and pose/ (SensReader writes all three per frame), so
  // that a frame missing one of them is skipped with a note naming the file instead of never existing.
  const std::vector<std::string> stems = UnionOfStems({depths, colors, pose_files});
  std::vector<Pose> poses(stems.size());
  const FrameSelection sel = index->SelectFrames(static_cast<int64_t>(stems.size()), [&](int64_t i) {
    const std::string& stem = stems[static_cast<size_t>(i)];
    const std::string no_depth = WhyMissing(dir / "depth" / (stem + ".png"), "depth image");
    if (!no_depth.empty()) return no_depth;
    if (!color_ext.count(stem))
      return StrCat((dir / "color" / (stem + ".jpg")).string(), ": colour image does not exist (nor ", stem,
                    ".jpeg or ", stem, ".png)");
    return ReadFramePose(dir / "pose" / (stem + ".txt"), &poses[static_cast<size_t>(i)]);
  });
  for (int64_t i : sel.kept) {
    const std::string& stem = stems[static_cast<size_t>(i)];
    IndexedFrame f;
    f.id = stem;
    f.rgb = dir / "color" / (stem + color_ext.at(stem));
    f.gt_depth = dir / "depth" / (stem + ".png");
    f.K = K_depth;
    f.cam_to_world = poses[static_cast<size_t>(i)];
    scene.frames.push_back(std::move(f));
  }
  index->AddSequence(std::move(scene), sel, [](IndexedSequence& s) { s.depth_size = ReadPngSize(s.frames.front().gt_depth); });
}

}  // namespace

// Decodes one indexed frame: depth (uint16 mm, the scene's size) and colour resized to it.
void LoadScanNetImages(const IndexedSequence& scene, const IndexedFrame& frame, Frame* f) {
  const cv::Mat raw_depth = ReadDepthImage(frame.gt_depth);
  RAYFUSION_CHECK(raw_depth.type() == CV_16UC1, frame.gt_depth.string(), ": ScanNet depth must be uint16 millimetres");
  // The scene's size is its first frame's: name that file too, since either may be the odd one.
  RAYFUSION_CHECK(raw_depth.size() == scene.depth_size, frame.gt_depth.string(), " is ", raw_depth.cols, "x",
                  raw_depth.rows, " but the scene's depth (and intrinsic_depth.txt) is ", scene.depth_size.width, "x",
                  scene.depth_size.height, " (the size of ", scene.frames.front().gt_depth.string(), ")");
  raw_depth.convertTo(f->gt_depth_m, CV_32F, 1.0 / scene.gt_units_per_metre);
  const cv::Mat rgb = ReadRgbImage(frame.rgb);
  if (rgb.size() == scene.depth_size) {
    f->rgb = rgb;
  } else {
    cv::resize(rgb, f->rgb, scene.depth_size, 0, 0, cv::INTER_AREA);
  }
}

DatasetIndex ListScanNet(const Config& cfg, Split split) {
  DatasetIndex index("scannet", "scene", ReaderOptions::FromConfig(cfg, split));
  const ReaderOptions& opt = index.options();
  index.Root("ScanNet root");
  const fs::path scans = opt.root / "scans";
  RAYFUSION_CHECK(fs::is_directory(scans), scans.string(),
                  ": folder does not exist; a ScanNet root holds scans/<scene>/{color,depth,pose,intrinsic} (data.root=",
                  opt.root.string(), ")");

  std::vector<std::string> available;
  for (const fs::path& dir : ListDirectories(scans)) available.push_back(dir.filename().string());
  std::vector<std::string> scene_ids = index.SplitSequences(available, "scene", scans, [&](const std::string& id) {
    return fs::is_directory(scans / id) ? std::string() : StrCat((scans / id).string(), " does not exist");
  });
  scene_ids.resize(index.SequencesToList(scene_ids.size()));
  for (const std::string& id : scene_ids) ListScene(scans / id, id, &index);
  index.CheckNotEmpty(StrCat(opt.root.string(), ": no ScanNet scene with usable frames for split ", SplitName(split), " (",
                             opt.split_key, "=", opt.split_name, ")"));
  return index;
}

}  // namespace rayfusion
