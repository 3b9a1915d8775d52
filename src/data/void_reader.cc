#include "data/void_reader.h"

#include <map>

#include "core/config.h"
#include "core/error.h"
#include "core/file_util.h"
#include "core/option_binder.h"
#include "data/reader_io.h"

namespace rayfusion {

namespace fs = std::filesystem;

namespace {

constexpr double kVoidDepthUnitsPerMetre = 256.0;

// The six list files, in the order of their columns.
enum Column { kImage, kSparse, kValidity, kGroundTruth, kPose, kIntrinsics, kNumColumns };
const char* const kColumnNames[kNumColumns] = {"image", "sparse_depth", "validity_map",
                                               "ground_truth", "absolute_pose", "intrinsics"};

// The split's list files: line i of each is the same frame.
struct VoidLists {
  std::vector<std::string> lines[kNumColumns];
  fs::path paths[kNumColumns];
  size_t num_lines = 0;
};

VoidLists ReadLists(const fs::path& base, const ReaderOptions& opt) {
  VoidLists lists;
  for (int c = 0; c < kNumColumns; ++c) {
    lists.paths[c] = base / StrCat(opt.split_name, "_", kColumnNames[c], ".txt");
    CheckFileExists(lists.paths[c], StrCat("VOID list file (", opt.split_key, "=", opt.split_name, ")"));
    lists.lines[c] = ReadLines(lists.paths[c]);
  }
  lists.num_lines = lists.lines[kImage].size();
  RAYFUSION_CHECK(lists.num_lines > 0, lists.paths[kImage].string(), ": list file lists no frames");
  for (int c = 1; c < kNumColumns; ++c)
    RAYFUSION_CHECK(lists.lines[c].size() == lists.num_lines, lists.paths[c].string(), " has ", lists.lines[c].size(),
                    " lines but ", lists.paths[kImage].string(), " has ", lists.num_lines,
                    ": line i of every list must be the same frame");
  return lists;
}

// The line indices of each data/<seq>/ folder (the image's grandparent), folders in order of first appearance.
std::vector<std::pair<std::string, std::vector<size_t>>> GroupBySequence(const VoidLists& lists) {
  std::vector<std::pair<std::string, std::vector<size_t>>> groups;
  std::map<std::string, size_t> group_of;
  for (size_t i = 0; i < lists.num_lines; ++i) {
    const fs::path image(lists.lines[kImage][i]);
    const fs::path seq_dir = image.parent_path().parent_path();
    RAYFUSION_CHECK(!seq_dir.empty() && seq_dir.parent_path().filename() == "data", lists.paths[kImage].string(), ":",
                    i + 1, ": '", lists.lines[kImage][i], "' is not of the form void_<N>/data/<seq>/image/<t>.png");
    auto [it, inserted] = group_of.try_emplace(seq_dir.string(), groups.size());
    if (inserted) groups.emplace_back(seq_dir.string(), std::vector<size_t>{});
    groups[it->second].second.push_back(i);
  }
  return groups;
}

// Lists the sequence of list lines `lines` into `index`; K.txt files are read once (K_cache).
void ListSequence(const std::string& id, const std::vector<size_t>& lines, const VoidLists& lists,
                  std::map<std::string, Intrinsics>* K_cache, DatasetIndex* index) {
  const fs::path& root = index->options().root;
  IndexedSequence seq;
  seq.info.id = id;
  seq.gt_units_per_metre = seq.sparse_units_per_metre = kVoidDepthUnitsPerMetre;
  std::vector<Pose> poses(lines.size());
  // A listed file that is missing skips its frame (warned, noted, or an error with
  // data.bad_frame_policy=error), as in the other readers; a frame is never dropped without a note.
  const FrameSelection sel = index->SelectFrames(static_cast<int64_t>(lines.size()), [&](int64_t j) {
    const size_t line = lines[static_cast<size_t>(j)];
    for (int c = 0; c < kNumColumns; ++c) {
      const std::string missing = WhyMissing(root / lists.lines[c][line], StrCat(kColumnNames[c], " file"));
      if (!missing.empty()) return StrCat(missing, " (listed in ", lists.paths[c].string(), ":", line + 1, ")");
    }
    return ReadFramePose(root / lists.lines[kPose][line], &poses[static_cast<size_t>(j)]);
  });
  for (int64_t j : sel.kept) {
    const size_t line = lines[static_cast<size_t>(j)];
    const std::string k_path = (root / lists.lines[kIntrinsics][line]).string();
    auto k = K_cache->find(k_path);
    if (k == K_cache->end()) k = K_cache->emplace(k_path, Intrinsics::FromNumbers(ReadNumbers(k_path, 9), k_path)).first;
    IndexedFrame e;
    e.id = fs::path(lists.lines[kImage][line]).stem().string();
    e.rgb = root / lists.lines[kImage][line];
    e.sparse_depth = root / lists.lines[kSparse][line];
    e.validity_map = root / lists.lines[kValidity][line];
    e.gt_depth = root / lists.lines[kGroundTruth][line];
    e.K = k->second;
    e.cam_to_world = poses[static_cast<size_t>(j)];
    seq.frames.push_back(std::move(e));
  }
  index->AddSequence(std::move(seq), sel);
}

}  // namespace

// Decodes one indexed frame: colour, ground truth, sparse depth masked by the validity map.
void LoadVoidImages(const IndexedSequence& sequence, const IndexedFrame& frame, Frame* f) {
  f->rgb = ReadRgbImageOfSize(frame.rgb, ReadPngSize(frame.gt_depth), frame.gt_depth);
  f->gt_depth_m = ReadDepthMetresOfSize(frame.gt_depth, sequence.gt_units_per_metre, f->rgb, frame.rgb);
  f->sparse_depth_m = ReadDepthMetresOfSize(frame.sparse_depth, sequence.sparse_units_per_metre, f->rgb, frame.rgb);
  const cv::Mat valid = ReadValidityMask(frame.validity_map);
  CheckSameSize(f->rgb, frame.rgb, valid, frame.validity_map);
  f->sparse_depth_m.setTo(0.0f, valid == 0);
}

void VoidOptions::Bind(OptionBinder& b) {
  b.Int("data.void.density", &density, "VOID variant: number of sparse points (150 | 500 | 1500)", 150, 1500);
}

DatasetIndex ListVoid(const Config& cfg, Split split) {
  DatasetIndex index("void", "sequence", ReaderOptions::FromConfig(cfg, split));
  const ReaderOptions& opt = index.options();
  const int64_t density = ReadOptions<VoidOptions>(cfg).density;
  index.Root("VOID root");
  const std::string variant = StrCat("void_", density);
  const fs::path base = opt.root / variant;
  RAYFUSION_CHECK(fs::is_directory(base), base.string(), ": folder does not exist (data.void.density=", density,
                  " selects ", variant, " under data.root=", opt.root.string(), ")");
  RAYFUSION_CHECK(opt.split_name == "train" || opt.split_name == "test", opt.split_key, "='", opt.split_name,
                  "': VOID splits are 'train' and 'test'");

  const VoidLists lists = ReadLists(base, opt);
  std::vector<std::pair<std::string, std::vector<size_t>>> groups = GroupBySequence(lists);
  groups.resize(index.SequencesToList(groups.size()));
  std::map<std::string, Intrinsics> K_cache;  // K.txt is shared by a sequence's frames
  for (const auto& [seq_dir, lines] : groups)
    ListSequence(StrCat(variant, "/", fs::path(seq_dir).filename().string()), lines, lists, &K_cache, &index);
  index.CheckNotEmpty(StrCat(base.string(), ": no VOID sequence with usable frames in split ", opt.split_name));
  return index;
}

}  // namespace rayfusion
