#include "data/sevenscenes_reader.h"

#include <spdlog/spdlog.h>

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
  const cv::Size expected = SevenScenesReader::DatasetImageSize();
  RAYFUSION_CHECK(size == expected, path.string(), " is ", size.width, "x", size.height, "; 7-Scenes images are ",
                  expected.width, "x", expected.height, " (its fixed intrinsics fx = fy = 585, cx = 320, cy = 240 are for that size)");
}

}  // namespace

Intrinsics SevenScenesReader::DatasetIntrinsics() {
  Intrinsics K;
  K.fx_px = 585.0;
  K.fy_px = 585.0;
  K.cx_px = 320.0;
  K.cy_px = 240.0;
  return K;
}

SevenScenesReader::SevenScenesReader(const Config& cfg, Split split) {
  const ReaderOptions opt = ReaderOptions::FromConfig(cfg, split);
  RAYFUSION_CHECK(fs::is_directory(opt.root), opt.root.string(), ": 7-Scenes folder does not exist (data.root)");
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
    notes_.push_back(StrCat(opt.split_key, " is empty: every seq-XX folder of ", scenes.size(), " scene(s)"));
  std::vector<std::pair<std::string, fs::path>> sequences;  // scene name, seq-XX folder
  for (const fs::path& scene : scenes)
    for (const fs::path& seq : SplitSequences(scene, opt)) sequences.emplace_back(FolderName(scene), seq);
  if (opt.max_sequences > 0 && static_cast<int64_t>(sequences.size()) > opt.max_sequences)
    sequences.resize(static_cast<size_t>(opt.max_sequences));
  for (const auto& [scene, dir] : sequences) IndexSequence(scene, dir, opt);
  RAYFUSION_CHECK(!sequences_.empty(), opt.root.string(), ": no 7-Scenes sequence with usable frames for split ",
                  SplitName(split), " (", opt.split_key, "=", opt.split_name, ")");
  notes_.push_back(
      "7-Scenes depth is not registered to colour (two cameras, as the dataset is published): the colour is used as "
      "recorded and K is the depth camera's (fx = fy = 585, cx = 320, cy = 240), so colour and depth may disagree by a "
      "few pixels near edges");
}

std::vector<fs::path> SevenScenesReader::SplitSequences(const fs::path& scene, const ReaderOptions& opt) {
  std::vector<fs::path> all;
  for (const fs::path& d : ListDirectories(scene))
    if (IsSequenceFolder(d)) all.push_back(d);
  if (opt.split_name.empty()) return all;
  const fs::path split_file = scene / (opt.split_name == "train" ? "TrainSplit.txt" : "TestSplit.txt");
  if (!fs::is_regular_file(split_file)) {
    const std::string msg = StrCat("split file ", split_file.string(), " (", opt.split_key, "=", opt.split_name,
                                   ") does not exist: using all ", all.size(), " sequences of ", scene.string());
    spdlog::warn("sevenscenes: {}", msg);
    notes_.push_back(msg);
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

void SevenScenesReader::IndexSequence(const std::string& scene_name, const fs::path& dir, const ReaderOptions& opt) {
  SceneSequence seq;
  seq.dir = dir;
  seq.info.id = StrCat(scene_name, "/", dir.filename().string());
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
  const FrameSelection sel = SelectFrames(static_cast<int64_t>(names.size()), opt, [&](int64_t i) {
    const std::string& name = names[static_cast<size_t>(i)];
    std::string why = WhyMissing(dir / (name + ".depth.png"), "depth image");
    if (why.empty()) why = WhyMissing(dir / (name + ".color.png"), "colour image");
    return why.empty() ? ReadFramePose(dir / (name + ".pose.txt"), &poses[static_cast<size_t>(i)]) : why;
  });
  for (int64_t i : sel.kept) seq.frames.push_back(FrameEntry{names[static_cast<size_t>(i)], poses[static_cast<size_t>(i)]});
  if (!ReportSequenceSelection("sevenscenes", StrCat("sequence ", seq.info.id), sel, &notes_)) return;
  for (const char* kind : {".depth.png", ".color.png"}) {
    const fs::path first = dir / (seq.frames.front().id + kind);
    CheckImageSize(first, ReadPngSize(first));
  }
  seq.info.num_frames = static_cast<int64_t>(seq.frames.size());
  sequences_.push_back(std::move(seq));
}

const SequenceInfo& SevenScenesReader::Sequence(int64_t sequence) const {
  return CheckedAt(sequences_, sequence, "sevenscenes", "sequence").info;
}

Frame SevenScenesReader::LoadFrame(int64_t sequence, int64_t frame) const {
  const SceneSequence& seq = CheckedAt(sequences_, sequence, "sevenscenes", "sequence");
  const FrameEntry& e = CheckedAt(seq.frames, frame, "sevenscenes", "frame", " in sequence " + seq.info.id);
  const fs::path depth_path = seq.dir / (e.id + ".depth.png");
  const fs::path color_path = seq.dir / (e.id + ".color.png");
  const cv::Mat raw_depth = ReadDepthImage(depth_path);
  RAYFUSION_CHECK(raw_depth.type() == CV_16UC1, depth_path.string(),
                  ": 7-Scenes depth must be a uint16 png (millimetres, 65535 = invalid)");
  CheckImageSize(depth_path, raw_depth.size());
  Frame f;
  f.sequence_id = seq.info.id;
  f.frame_id = e.id;
  f.index = frame;
  raw_depth.convertTo(f.gt_depth_m, CV_32F, 1.0 / kDepthUnitsPerMetre);
  f.gt_depth_m.setTo(0.0f, raw_depth == kInvalidDepth);
  f.rgb = ReadRgbImage(color_path);
  CheckImageSize(color_path, f.rgb.size());
  f.sparse_depth_m = cv::Mat::zeros(raw_depth.size(), CV_32F);
  f.K = DatasetIntrinsics();
  f.cam_to_world = e.cam_to_world;
  f.has_pose = true;
  return f;
}

}  // namespace rayfusion
