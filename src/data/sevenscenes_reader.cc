#include "data/sevenscenes_reader.h"

#include <algorithm>
#include <cctype>
#include <iterator>

#include "core/config.h"
#include "core/error.h"
#include "data/reader_io.h"

namespace rayfusion {

namespace fs = std::filesystem;

namespace {

constexpr double kDepthUnitsPerMetre = 1000.0;  // uint16 millimetres
constexpr uint16_t kInvalidDepth = 65535;
const char* const kSuffixes[] = {".color.png", ".depth.png", ".pose.txt"};

bool EndsWith(const std::string& s, const std::string& suffix) {
  return s.size() > suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

bool IsSequenceFolder(const fs::path& dir) { return dir.filename().string().rfind("seq-", 0) == 0; }

bool IsScene(const fs::path& dir) {
  if (fs::is_regular_file(dir / "TrainSplit.txt") || fs::is_regular_file(dir / "TestSplit.txt")) return true;
  const std::vector<fs::path> subs = ListDirectories(dir);
  return std::any_of(subs.begin(), subs.end(), IsSequenceFolder);
}

// "sequence1" -> "seq-01" (the split files' spelling), "seq-01" as is; "" when the line is neither.
std::string SequenceFolderOf(const std::string& line) {
  std::string lower = line;
  std::transform(lower.begin(), lower.end(), lower.begin(), [](unsigned char c) { return std::tolower(c); });
  if (IsSequenceFolder(lower)) return line;
  const std::string prefix = "sequence";
  const std::string digits = lower.rfind(prefix, 0) == 0 ? lower.substr(prefix.size()) : std::string();
  if (digits.empty() || digits.size() > 4 || !std::all_of(digits.begin(), digits.end(), [](unsigned char c) { return std::isdigit(c) != 0; })) return std::string();
  const int n = std::stoi(digits);
  return StrCat("seq-", n < 10 ? "0" : "", n);
}

void CheckImageSize(const fs::path& path, cv::Size size) {
  const cv::Size expected = SevenScenesImageSize();
  RAYFUSION_CHECK(size == expected, path.string(), " is ", size.width, "x", size.height, "; 7-Scenes images are ",
                  expected.width, "x", expected.height, " (its fixed intrinsics fx = fy = 585, cx = 320, cy = 240 are for that size)");
}

}  // namespace

Intrinsics SevenScenesIntrinsics() {
  Intrinsics K;
  K.fx_px = 585.0;
  K.fy_px = 585.0;
  K.cx_px = 320.0;
  K.cy_px = 240.0;
  return K;
}

namespace {

// The seq-XX folders of `scene` in the split.
std::vector<fs::path> SplitSequences(const fs::path& scene, DatasetIndex* index) {
  const ReaderOptions& opt = index->options();
  std::vector<fs::path> all;
  for (const fs::path& d : ListDirectories(scene))
    if (IsSequenceFolder(d)) all.push_back(d);
  if (opt.split_name.empty()) return all;
  const fs::path split_file = scene / (opt.split_name == "train" ? "TrainSplit.txt" : "TestSplit.txt");
  RAYFUSION_CHECK(!fs::exists(split_file) || fs::is_regular_file(split_file), split_file.string(), " (",
                  opt.split_key, "=", opt.split_name, ") is not a file");
  if (!fs::exists(split_file)) {
    index->Warn(StrCat("split file ", split_file.string(), " (", opt.split_key, "=", opt.split_name,
                       ") does not exist: using all ", all.size(), " sequences of ", scene.string()));
    return all;
  }
  std::vector<fs::path> listed;
  for (const TextLine& line : ReadTextLines(split_file)) {
    const std::string folder = SequenceFolderOf(line.text);
    RAYFUSION_CHECK(!folder.empty(), split_file.string(), ":", line.number, ": '", line.text,
                    "' is not a sequence name (sequence<N>, meaning seq-<NN>)");
    RAYFUSION_CHECK(fs::is_directory(scene / folder), split_file.string(), ":", line.number, " names '", line.text,
                    "' but ", (scene / folder).string(), " does not exist");
    listed.push_back(scene / folder);
  }
  RAYFUSION_CHECK(!listed.empty(), split_file.string(), ": split file lists no sequences");
  return listed;
}

// Lists the seq-XX folder `dir` of scene `scene_name` into `index`.
void ListSequence(const std::string& scene_name, const fs::path& dir, DatasetIndex* index) {
  IndexedSequence seq;
  seq.info.id = StrCat(scene_name, "/", dir.filename().string());
  seq.gt_units_per_metre = kDepthUnitsPerMetre;
  // The frame names of each kind of file ("frame-000000"), so that a frame missing one is a noted skip.
  std::vector<std::vector<fs::path>> listings(std::size(kSuffixes));
  for (const fs::path& p : ListFiles(dir, {".png", ".txt"})) {
    const std::string name = p.filename().string();
    for (size_t k = 0; k < std::size(kSuffixes); ++k)
      if (EndsWith(name, kSuffixes[k])) listings[k].emplace_back(name.substr(0, name.size() - std::string(kSuffixes[k]).size()));
  }
  const std::vector<std::string> names = UnionOfStems(listings);
  RAYFUSION_CHECK(!names.empty(), dir.string(), ": no frame-XXXXXX.color.png / .depth.png / .pose.txt files");
  std::vector<Pose> poses(names.size());
  const FrameSelection sel = index->SelectFrames(static_cast<int64_t>(names.size()), [&](int64_t i) {
    const std::string& name = names[static_cast<size_t>(i)];
    std::string why = WhyMissing(dir / (name + ".depth.png"), "depth image");
    if (why.empty()) why = WhyMissing(dir / (name + ".color.png"), "colour image");
    return why.empty() ? ReadFramePose(dir / (name + ".pose.txt"), &poses[static_cast<size_t>(i)]) : why;
  });
  for (int64_t i : sel.kept) {
    const std::string& name = names[static_cast<size_t>(i)];
    IndexedFrame f;
    f.id = name;
    f.gt_depth = dir / (name + ".depth.png");
    f.rgb = dir / (name + ".color.png");
    f.K = SevenScenesIntrinsics();
    f.cam_to_world = poses[static_cast<size_t>(i)];
    seq.frames.push_back(std::move(f));
  }
  index->AddSequence(std::move(seq), sel, [](IndexedSequence& s) {
    for (const fs::path& first : {s.frames.front().gt_depth, s.frames.front().rgb}) CheckImageSize(first, ReadPngSize(first));
  });
}

}  // namespace

// Decodes one indexed frame: depth (uint16 mm, 65535 read as 0) and colour, both 640x480.
void LoadSevenScenesImages(const IndexedSequence& sequence, const IndexedFrame& frame, Frame* f) {
  const cv::Mat raw_depth = ReadDepthImage(frame.gt_depth);
  RAYFUSION_CHECK(raw_depth.type() == CV_16UC1, frame.gt_depth.string(),
                  ": 7-Scenes depth must be a uint16 png (millimetres, 65535 = invalid)");
  CheckImageSize(frame.gt_depth, raw_depth.size());
  raw_depth.convertTo(f->gt_depth_m, CV_32F, 1.0 / sequence.gt_units_per_metre);
  f->gt_depth_m.setTo(0.0f, raw_depth == kInvalidDepth);
  f->rgb = ReadRgbImageOfSize(frame.rgb, raw_depth.size(), frame.gt_depth);
}

DatasetIndex ListSevenScenes(const Config& cfg, Split split) {
  DatasetIndex index("sevenscenes", "sequence", ReaderOptions::FromConfig(cfg, split));
  const ReaderOptions& opt = index.options();
  index.Root("7-Scenes folder");
  RAYFUSION_CHECK(opt.split_name.empty() || opt.split_name == "train" || opt.split_name == "test", opt.split_key, "='",
                  opt.split_name, "': 7-Scenes splits are 'train' (TrainSplit.txt) and 'test' (TestSplit.txt), or empty "
                  "for every sequence");
  std::vector<fs::path> scenes;
  if (IsScene(opt.root)) {
    scenes.push_back(opt.root);
  } else {
    for (const fs::path& d : ListDirectories(opt.root))
      if (IsScene(d)) scenes.push_back(d);
    RAYFUSION_CHECK(!scenes.empty(), opt.root.string(), ": no 7-Scenes scene here nor in its sub-folders (a scene folder "
                    "holds seq-XX/frame-XXXXXX.{color.png,depth.png,pose.txt} and TrainSplit.txt / TestSplit.txt)");
  }
  if (opt.split_name.empty())
    index.Note(StrCat(opt.split_key, " is empty: every seq-XX folder of ", scenes.size(), " scene(s)"));
  std::vector<std::pair<std::string, fs::path>> sequences;  // scene name, seq-XX folder
  for (const fs::path& scene : scenes)
    for (const fs::path& seq : SplitSequences(scene, &index)) sequences.emplace_back(FolderName(scene), seq);
  sequences.resize(index.SequencesToList(sequences.size()));
  for (const auto& [scene, dir] : sequences) ListSequence(scene, dir, &index);
  index.CheckNotEmpty(StrCat(opt.root.string(), ": no 7-Scenes sequence with usable frames for split ", SplitName(split),
                             " (", opt.split_key, "=", opt.split_name, ")"));
  index.Note(
      "7-Scenes depth is not registered to colour (two cameras, as the dataset is published): the colour is used as "
      "recorded and K is the depth camera's (fx = fy = 585, cx = 320, cy = 240), so colour and depth may disagree by a "
      "few pixels near edges");
  return index;
}

}  // namespace rayfusion
