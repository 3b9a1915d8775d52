#include "data/folder_reader.h"

#include <spdlog/spdlog.h>

#include <map>

#include "core/config.h"
#include "core/error.h"
#include "core/file_util.h"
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

}  // namespace

FolderReader::FolderReader(const Config& cfg, Split split) {
  const ReaderOptions opt = ReaderOptions::FromConfig(cfg, split);
  sparse_units_per_metre_ = cfg.GetDouble("data.folder.sparse_scale");
  gt_units_per_metre_ = cfg.GetDouble("data.folder.gt_scale");
  pose_format_ = cfg.GetString("data.folder.pose_format");
  RAYFUSION_CHECK(fs::is_directory(opt.root), opt.root.string(), ": recording folder does not exist (data.root)");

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
  if (opt.max_sequences > 0 && static_cast<int64_t>(dirs.size()) > opt.max_sequences)
    dirs.resize(static_cast<size_t>(opt.max_sequences));
  for (const fs::path& d : dirs) IndexSequence(d, opt);
  RAYFUSION_CHECK(!sequences_.empty(), opt.root.string(), ": no recording with usable frames",
                  WhatWasLeftOut(notes_));
}

void FolderReader::IndexSequence(const fs::path& dir, const ReaderOptions& opt) {
  FolderSequence seq;
  seq.dir = dir;
  seq.info.id = FolderName(dir);
  seq.K = ReadKTxt(dir / "K.txt");
  const std::vector<fs::path> rgb = ListFiles(dir / "rgb", {".png", ".jpg", ".jpeg"});
  RAYFUSION_CHECK(!rgb.empty(), (dir / "rgb").string(), ": no png or jpg images");
  RAYFUSION_CHECK(fs::is_directory(dir / "sparse"), (dir / "sparse").string(),
                  ": folder does not exist (sparse/<stem>.png, value / data.folder.sparse_scale = metres)");
  seq.has_gt = fs::is_directory(dir / "gt");
  for (size_t i = 1; i < rgb.size(); ++i)
    RAYFUSION_CHECK(rgb[i].stem() != rgb[i - 1].stem(), rgb[i].string(), " and ", rgb[i - 1].string(),
                    " have the same stem: frames are paired by stem, keep one");
  std::map<std::string, fs::path> rgb_of;  // stem -> rgb file
  for (const fs::path& p : rgb) rgb_of.emplace(p.stem().string(), p);
  // The frames are every stem of rgb/, sparse/ and gt/ (each frame needs all of them), so that a frame
  // missing one is skipped with a note naming the file instead of never existing. poses/ is not part of
  // it: a trajectory may hold more poses than the frames exported.
  const std::vector<std::string> stems =
      UnionOfStems({rgb, ListFiles(dir / "sparse", {".png"}),
                    seq.has_gt ? ListFiles(dir / "gt", {".png"}) : std::vector<fs::path>{}});

  // Poses: poses.txt, else poses/<stem>.txt, else none.
  const fs::path poses_txt = dir / "poses.txt";
  const fs::path poses_dir = dir / "poses";
  std::vector<PoseEntry> entries;
  // pose_line[i]: the poses.txt entry of candidate frame i (-1: none). One pose per frame in frame order;
  // when a frame's rgb is missing, "the frames" may mean the rgb files or every candidate: either count fits.
  std::vector<int64_t> pose_line(stems.size(), -1);
  std::string format = pose_format_;
  if (fs::is_regular_file(poses_txt)) {
    seq.has_poses = true;
    const std::vector<std::string> lines = ReadLines(poses_txt);
    for (size_t k = 0; k < lines.size(); ++k) {
      const std::string source = StrCat(poses_txt.string(), " entry ", k + 1);
      entries.push_back(PoseEntry{ParseLineNumbers(lines[k], source), source});
    }
    if (entries.size() == stems.size()) {
      for (size_t i = 0; i < stems.size(); ++i) pose_line[i] = static_cast<int64_t>(i);
    } else if (entries.size() == rgb.size()) {
      int64_t k = 0;
      for (size_t i = 0; i < stems.size(); ++i)
        if (rgb_of.count(stems[i])) pose_line[i] = k++;
    } else {
      Fail(poses_txt.string(), " holds ", entries.size(), " poses but ", (dir / "rgb").string(), " holds ", rgb.size(),
           " frames", stems.size() != rgb.size() ? StrCat(" (", stems.size(), " with those of sparse/ and gt/)") : "",
           ": one pose per frame, in frame order");
    }
    if (format == "auto") {
      const size_t n = entries.front().values.size();
      RAYFUSION_CHECK(n == 16 || n == 12 || n == 8, entries.front().source, ": ", n,
                      " numbers; expected 16 (flattened 4x4), 12 (3x4) or 8 (TUM t x y z qx qy qz qw)");
      format = n == 8 ? "tum" : "matrix";
    }
    for (const PoseEntry& e : entries) {
      const size_t n = e.values.size();
      if (format == "tum")
        RAYFUSION_CHECK(n == 8, e.source, ": ", n, " numbers; a TUM line is t x y z qx qy qz qw (data.folder.pose_format=",
                        pose_format_, ")");
      else
        RAYFUSION_CHECK(n == 16 || n == 12, e.source, ": ", n,
                        " numbers; a matrix line is a flattened 4x4 (16) or 3x4 (12) (data.folder.pose_format=",
                        pose_format_, ")");
    }
  } else if (fs::is_directory(poses_dir)) {
    seq.has_poses = true;
    format = "matrix";
  } else {
    notes_.push_back(StrCat("recording ", seq.info.id, ": no poses.txt or poses/ folder: has_pose = false, frames run single-view"));
  }

  std::vector<Pose> poses(stems.size());
  const FrameSelection sel = SelectFrames(static_cast<int64_t>(stems.size()), opt, [&](int64_t i) {
    const std::string& stem = stems[static_cast<size_t>(i)];
    if (!rgb_of.count(stem)) {
      for (const char* ext : {".png", ".jpg", ".jpeg"}) {  // something else under the name (a folder)
        const fs::path other = dir / "rgb" / (stem + ext);
        if (fs::exists(other)) return StrCat(other.string(), ": colour image is not a file");
      }
      return StrCat((dir / "rgb" / (stem + ".png")).string(), ": colour image does not exist (nor a .jpg)");
    }
    const std::string& rgb_name = rgb_of.at(stem).string();
    std::string why = WhyMissing(dir / "sparse" / (stem + ".png"), StrCat("sparse depth of ", rgb_name));
    if (why.empty() && seq.has_gt) why = WhyMissing(dir / "gt" / (stem + ".png"), StrCat("ground truth of ", rgb_name));
    if (!why.empty() || !seq.has_poses) return why;
    Pose& pose = poses[static_cast<size_t>(i)];
    if (entries.empty()) {
      const fs::path p = poses_dir / (stem + ".txt");
      std::vector<double> values;
      why = ReadFrameNumbers(p, StrCat("pose of ", rgb_name), &values);
      return why.empty() ? PoseFromEntry(PoseEntry{values, p.string()}, format, &pose) : why;
    }
    return PoseFromEntry(entries[static_cast<size_t>(pose_line[static_cast<size_t>(i)])], format, &pose);
  });
  for (int64_t i : sel.kept) {
    const std::string& stem = stems[static_cast<size_t>(i)];
    seq.frames.push_back(FrameEntry{stem, rgb_of.at(stem), poses[static_cast<size_t>(i)]});
  }
  if (!ReportSequenceSelection("folder", StrCat("recording ", seq.info.id), sel, &notes_)) return;
  seq.info.num_frames = static_cast<int64_t>(seq.frames.size());
  sequences_.push_back(std::move(seq));
}

const SequenceInfo& FolderReader::Sequence(int64_t sequence) const {
  return CheckedAt(sequences_, sequence, "folder", "sequence").info;
}

Frame FolderReader::LoadFrame(int64_t sequence, int64_t frame) const {
  const FolderSequence& seq = CheckedAt(sequences_, sequence, "folder", "sequence");
  const FrameEntry& e = CheckedAt(seq.frames, frame, "folder", "frame", " in recording " + seq.info.id);
  Frame f;
  f.sequence_id = seq.info.id;
  f.frame_id = e.stem;
  f.index = frame;
  f.rgb = ReadRgbImage(e.rgb);
  const fs::path sparse_path = seq.dir / "sparse" / (e.stem + ".png");
  f.sparse_depth_m = ReadDepthMetres(sparse_path, sparse_units_per_metre_);
  CheckSameSize(f.rgb, e.rgb, f.sparse_depth_m, sparse_path);
  if (seq.has_gt) {
    const fs::path gt_path = seq.dir / "gt" / (e.stem + ".png");
    f.gt_depth_m = ReadDepthMetres(gt_path, gt_units_per_metre_);
    CheckSameSize(f.rgb, e.rgb, f.gt_depth_m, gt_path);
  }
  f.K = seq.K;
  f.cam_to_world = e.cam_to_world;
  f.has_pose = seq.has_poses;
  return f;
}

}  // namespace rayfusion
