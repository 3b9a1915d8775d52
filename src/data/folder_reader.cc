#include "data/folder_reader.h"

#include <cmath>
#include <map>

#include "core/config.h"
#include "core/error.h"
#include "core/file_util.h"
#include "core/option_binder.h"
#include "data/reader_io.h"

namespace rayfusion {

namespace fs = std::filesystem;

namespace {

// One entry of poses.txt, kept as numbers until the frame is selected (an invalid one may be skipped).
struct PoseEntry {
  std::vector<double> values;
  std::string source;  // "poses.txt entry k"
};

// Why `entry` is not a valid pose in `format` ("matrix" or "tum"), or empty; sets *pose when valid.
std::string PoseFromEntry(const PoseEntry& entry, const std::string& format, Pose* pose) {
  const std::vector<double>& v = entry.values;
  if (format == "tum") {
    // The timestamp is not used (lines match frames in order), but a non-finite one is a corrupt line.
    if (!std::isfinite(v[0])) return StrCat(entry.source, ": invalid TUM pose: timestamp ", v[0], " is not finite");
    try {
      *pose = Pose::FromQuaternion(v[4], v[5], v[6], v[7], cv::Vec3d(v[1], v[2], v[3]), entry.source);
    } catch (const Error& e) {
      return StrCat(entry.source, ": invalid TUM pose: ", e.what());
    }
    return std::string();
  }
  std::string why;
  if (!Pose::IsValidMatrix(v, 1e-3, &why)) return StrCat(entry.source, ": invalid pose: ", why);
  *pose = Pose::FromNumbers(v, entry.source);
  return std::string();
}

// A recording's frame files: the candidates are every stem of rgb/, sparse/ and gt/.
struct FolderFiles {
  fs::path dir;
  std::vector<fs::path> rgb;
  std::map<std::string, fs::path> rgb_of;  // stem -> rgb file
  std::vector<std::string> stems;
  bool has_gt = false;
};

FolderFiles ListFolderFiles(const fs::path& dir) {
  FolderFiles files;
  files.dir = dir;
  files.rgb = ListFiles(dir / "rgb", {".png", ".jpg", ".jpeg"});
  RAYFUSION_CHECK(!files.rgb.empty(), (dir / "rgb").string(), ": no png or jpg images");
  RAYFUSION_CHECK(fs::is_directory(dir / "sparse"), (dir / "sparse").string(),
                  ": folder does not exist (sparse/<stem>.png, value / data.folder.sparse_scale = metres)");
  files.has_gt = fs::is_directory(dir / "gt");
  for (size_t i = 1; i < files.rgb.size(); ++i)
    RAYFUSION_CHECK(files.rgb[i].stem() != files.rgb[i - 1].stem(), files.rgb[i].string(), " and ",
                    files.rgb[i - 1].string(), " have the same stem: frames are paired by stem, keep one");
  for (const fs::path& p : files.rgb) files.rgb_of.emplace(p.stem().string(), p);
  // The frames are every stem of rgb/, sparse/ and gt/ (each frame needs all of them), so that a frame
  // missing one is skipped with a note naming the file instead of never existing. poses/ is not part of
  // it: a trajectory may hold more poses than the frames exported.
  files.stems = UnionOfStems({files.rgb, ListFiles(dir / "sparse", {".png"}),
                              files.has_gt ? ListFiles(dir / "gt", {".png"}) : std::vector<fs::path>{}});
  return files;
}

// A recording's poses before its frames are selected: poses.txt, else poses/<stem>.txt, else none.
struct FolderPoses {
  bool has_poses = false;
  std::string format;               // "matrix" or "tum"
  std::vector<PoseEntry> entries;   // poses.txt; empty: poses/<stem>.txt files (or none)
  std::vector<int64_t> pose_line;   // the entry of candidate frame i (-1: none)
};

// poses.txt: one pose per frame in frame order; when a frame's rgb is missing, "the frames" may mean the rgb
// files or every candidate: either count fits. `pose_format` is data.folder.pose_format.
FolderPoses ReadPosesTxt(const fs::path& poses_txt, const FolderFiles& files, const std::string& pose_format) {
  FolderPoses poses;
  poses.has_poses = true;
  poses.format = pose_format;
  poses.pose_line.assign(files.stems.size(), -1);
  const std::vector<std::string> lines = ReadLines(poses_txt);
  for (size_t k = 0; k < lines.size(); ++k) {
    const std::string source = StrCat(poses_txt.string(), " entry ", k + 1);
    poses.entries.push_back(PoseEntry{ParseLineNumbers(lines[k], source), source});
  }
  const size_t n_entries = poses.entries.size(), n_stems = files.stems.size(), n_rgb = files.rgb.size();
  if (n_entries == n_stems) {
    for (size_t i = 0; i < n_stems; ++i) poses.pose_line[i] = static_cast<int64_t>(i);
  } else if (n_entries == n_rgb) {
    int64_t k = 0;
    for (size_t i = 0; i < n_stems; ++i)
      if (files.rgb_of.count(files.stems[i])) poses.pose_line[i] = k++;
  } else {
    Fail(poses_txt.string(), " holds ", n_entries, " poses but ", (files.dir / "rgb").string(), " holds ", n_rgb,
         " frames", n_stems != n_rgb ? StrCat(" (", n_stems, " with those of sparse/ and gt/)") : "",
         ": one pose per frame, in frame order");
  }
  if (poses.format == "auto") {
    const size_t n = poses.entries.front().values.size();
    RAYFUSION_CHECK(n == 16 || n == 12 || n == 8, poses.entries.front().source, ": ", n,
                    " numbers; expected 16 (flattened 4x4), 12 (3x4) or 8 (TUM t x y z qx qy qz qw)");
    poses.format = n == 8 ? "tum" : "matrix";
  }
  for (const PoseEntry& e : poses.entries) {
    const size_t n = e.values.size();
    if (poses.format == "tum")
      RAYFUSION_CHECK(n == 8, e.source, ": ", n, " numbers; a TUM line is t x y z qx qy qz qw (data.folder.pose_format=",
                      pose_format, ")");
    else
      RAYFUSION_CHECK(n == 16 || n == 12, e.source, ": ", n,
                      " numbers; a matrix line is a flattened 4x4 (16) or 3x4 (12) (data.folder.pose_format=",
                      pose_format, ")");
  }
  return poses;
}

// Why candidate frame i cannot be used, or ""; sets *pose when the recording has poses.
std::string WhyFrameInvalid(const FolderFiles& files, const FolderPoses& poses, size_t i, Pose* pose) {
  const std::string& stem = files.stems[i];
  const fs::path& dir = files.dir;
  if (!files.rgb_of.count(stem)) {
    for (const char* ext : {".png", ".jpg", ".jpeg"}) {  // something else under the name (a folder)
      const fs::path other = dir / "rgb" / (stem + ext);
      if (fs::exists(other)) return StrCat(other.string(), ": colour image is not a file");
    }
    return StrCat((dir / "rgb" / (stem + ".png")).string(), ": colour image does not exist (nor a .jpg)");
  }
  const std::string& rgb_name = files.rgb_of.at(stem).string();
  std::string why = WhyMissing(dir / "sparse" / (stem + ".png"), StrCat("sparse depth of ", rgb_name));
  if (why.empty() && files.has_gt) why = WhyMissing(dir / "gt" / (stem + ".png"), StrCat("ground truth of ", rgb_name));
  if (!why.empty() || !poses.has_poses) return why;
  if (poses.entries.empty()) {
    const fs::path p = dir / "poses" / (stem + ".txt");
    std::vector<double> values;
    why = ReadFrameNumbers(p, StrCat("pose of ", rgb_name), &values);
    return why.empty() ? PoseFromEntry(PoseEntry{values, p.string()}, poses.format, pose) : why;
  }
  return PoseFromEntry(poses.entries[static_cast<size_t>(poses.pose_line[i])], poses.format, pose);
}

// The data.folder.* keys.
// Lists the recording `dir` into `index`.
void ListRecording(const fs::path& dir, const FolderOptions& options, DatasetIndex* index) {
  IndexedSequence seq;
  seq.info.id = FolderName(dir);
  seq.sparse_units_per_metre = options.sparse_units_per_metre;
  seq.gt_units_per_metre = options.gt_units_per_metre;
  const Intrinsics K = ReadKTxt(dir / "K.txt");
  const FolderFiles files = ListFolderFiles(dir);
  FolderPoses poses;
  RAYFUSION_CHECK(!fs::exists(dir / "poses.txt") || fs::is_regular_file(dir / "poses.txt"),
                  (dir / "poses.txt").string(), " is not a file");
  if (fs::is_regular_file(dir / "poses.txt")) {
    poses = ReadPosesTxt(dir / "poses.txt", files, options.pose_format);
  } else if (fs::is_directory(dir / "poses")) {
    poses.has_poses = true;
    poses.format = "matrix";
  } else {
    index->Note(StrCat(index->Where(seq.info.id), ": no poses.txt or poses/ folder: has_pose = false, frames run single-view"));
  }

  std::vector<Pose> frame_poses(files.stems.size());
  const FrameSelection sel = index->SelectFrames(static_cast<int64_t>(files.stems.size()), [&](int64_t i) {
    return WhyFrameInvalid(files, poses, static_cast<size_t>(i), &frame_poses[static_cast<size_t>(i)]);
  });
  for (int64_t i : sel.kept) {
    const std::string& stem = files.stems[static_cast<size_t>(i)];
    IndexedFrame f;
    f.id = stem;
    f.rgb = files.rgb_of.at(stem);
    f.sparse_depth = dir / "sparse" / (stem + ".png");
    if (files.has_gt) f.gt_depth = dir / "gt" / (stem + ".png");
    f.K = K;
    f.cam_to_world = frame_poses[static_cast<size_t>(i)];
    f.has_pose = poses.has_poses;
    seq.frames.push_back(std::move(f));
  }
  index->AddSequence(std::move(seq), sel);
}

}  // namespace

void FolderOptions::Bind(OptionBinder& b) {
  b.Real("data.folder.sparse_scale", &sparse_units_per_metre, "folder reader: sparse png value per metre (1000 = mm, 256 = KITTI/VOID)", 1e-6, kUnbounded);
  b.Real("data.folder.gt_scale", &gt_units_per_metre, "folder reader: ground-truth png value per metre", 1e-6, kUnbounded);
  b.Choice("data.folder.pose_format", &pose_format, "folder reader poses.txt format: auto | matrix (16 numbers a line) | tum (t x y z qx qy qz qw)",
           {"auto", "matrix", "tum"});
}

DatasetIndex ListFolder(const Config& cfg, Split split) {
  DatasetIndex index("folder", "recording", ReaderOptions::FromConfig(cfg, split));
  const ReaderOptions& opt = index.options();
  const FolderOptions options = ReadOptions<FolderOptions>(cfg);
  index.Root("recording folder");
  std::vector<fs::path> dirs;
  if (fs::is_regular_file(opt.root / "K.txt")) {
    dirs.push_back(opt.root);
  } else {
    for (const fs::path& d : ListDirectories(opt.root))
      if (fs::is_regular_file(d / "K.txt")) dirs.push_back(d);
    RAYFUSION_CHECK(!dirs.empty(), (opt.root / "K.txt").string(),
                    ": missing (nor does any sub-folder have a K.txt); a recording folder needs K.txt, the 3x3 "
                    "intrinsics in pixels at the rgb resolution: intrinsics are never guessed");
  }
  dirs.resize(index.SequencesToList(dirs.size()));
  for (const fs::path& d : dirs) ListRecording(d, options, &index);
  index.CheckNotEmpty(StrCat(opt.root.string(), ": no recording with usable frames"));
  return index;
}

}  // namespace rayfusion
