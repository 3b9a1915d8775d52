#include "data/void_reader.h"

#include <spdlog/spdlog.h>

#include <map>

#include "core/config.h"
#include "core/error.h"
#include "core/file_util.h"
#include "data/reader_io.h"

namespace rayfusion {

namespace fs = std::filesystem;

namespace {

constexpr double kVoidDepthUnitsPerMetre = 256.0;

// The six list files, in the order of their columns.
enum Column { kImage, kSparse, kValidity, kGroundTruth, kPose, kIntrinsics, kNumColumns };
const char* const kColumnNames[kNumColumns] = {"image", "sparse_depth", "validity_map",
                                               "ground_truth", "absolute_pose", "intrinsics"};

}  // namespace

VoidReader::VoidReader(const Config& cfg, Split split) {
  const ReaderOptions opt = ReaderOptions::FromConfig(cfg, split);
  const int64_t density = cfg.GetInt("data.void.density");
  RAYFUSION_CHECK(fs::is_directory(opt.root), opt.root.string(), ": VOID root does not exist (data.root)");
  const std::string variant = StrCat("void_", density);
  const fs::path base = opt.root / variant;
  RAYFUSION_CHECK(fs::is_directory(base), base.string(), ": folder does not exist (data.void.density=", density,
                  " selects ", variant, " under data.root=", opt.root.string(), ")");
  RAYFUSION_CHECK(opt.split_name == "train" || opt.split_name == "test", opt.split_key, "='", opt.split_name,
                  "': VOID splits are 'train' and 'test'");

  // Every list, then the frame count they must share.
  std::vector<std::string> lists[kNumColumns];
  fs::path list_paths[kNumColumns];
  for (int c = 0; c < kNumColumns; ++c) {
    list_paths[c] = base / StrCat(opt.split_name, "_", kColumnNames[c], ".txt");
    CheckFileExists(list_paths[c], StrCat("VOID list file (", opt.split_key, "=", opt.split_name, ")"));
    lists[c] = ReadLines(list_paths[c]);
  }
  const size_t num_lines = lists[kImage].size();
  RAYFUSION_CHECK(num_lines > 0, list_paths[kImage].string(), ": list file lists no frames");
  for (int c = 1; c < kNumColumns; ++c)
    RAYFUSION_CHECK(lists[c].size() == num_lines, list_paths[c].string(), " has ", lists[c].size(), " lines but ",
                    list_paths[kImage].string(), " has ", num_lines, ": line i of every list must be the same frame");

  // Group line indices by data/<seq>/ (the image's grandparent folder), in order of first appearance.
  std::vector<std::string> order;
  std::map<std::string, std::vector<size_t>> lines_of;
  for (size_t i = 0; i < num_lines; ++i) {
    const fs::path image(lists[kImage][i]);
    const fs::path seq_dir = image.parent_path().parent_path();
    RAYFUSION_CHECK(!seq_dir.empty() && seq_dir.parent_path().filename() == "data", list_paths[kImage].string(),
                    ":", i + 1, ": '", lists[kImage][i], "' is not of the form void_<N>/data/<seq>/image/<t>.png");
    auto [it, inserted] = lines_of.try_emplace(seq_dir.string());
    if (inserted) order.push_back(seq_dir.string());
    it->second.push_back(i);
  }
  if (opt.max_sequences > 0 && static_cast<int64_t>(order.size()) > opt.max_sequences)
    order.resize(static_cast<size_t>(opt.max_sequences));

  std::map<std::string, Intrinsics> K_cache;  // K.txt is shared by a sequence's frames
  for (const std::string& seq_key : order) {
    const std::vector<size_t>& lines = lines_of.at(seq_key);
    VoidSequence seq;
    seq.info.id = StrCat(variant, "/", fs::path(seq_key).filename().string());
    std::vector<Pose> poses(lines.size());
    // A listed file that is missing skips its frame (warned, noted, or an error with
    // data.bad_frame_policy=error), as in the other readers; a frame is never dropped without a note.
    const FrameSelection sel = SelectFrames(static_cast<int64_t>(lines.size()), opt, [&](int64_t j) {
      const size_t line = lines[static_cast<size_t>(j)];
      for (int c = 0; c < kNumColumns; ++c) {
        const std::string missing = WhyMissing(opt.root / lists[c][line], StrCat(kColumnNames[c], " file"));
        if (!missing.empty()) return StrCat(missing, " (listed in ", list_paths[c].string(), ":", line + 1, ")");
      }
      return ReadFramePose(opt.root / lists[kPose][line], &poses[static_cast<size_t>(j)]);
    });
    for (int64_t j : sel.kept) {
      const size_t line = lines[static_cast<size_t>(j)];
      const std::string k_path = (opt.root / lists[kIntrinsics][line]).string();
      auto k = K_cache.find(k_path);
      if (k == K_cache.end()) k = K_cache.emplace(k_path, Intrinsics::FromNumbers(ReadNumbers(k_path, 9), k_path)).first;
      FrameEntry e;
      e.stem = fs::path(lists[kImage][line]).stem().string();
      e.image = opt.root / lists[kImage][line];
      e.sparse_depth = opt.root / lists[kSparse][line];
      e.validity_map = opt.root / lists[kValidity][line];
      e.ground_truth = opt.root / lists[kGroundTruth][line];
      e.K = k->second;
      e.cam_to_world = poses[static_cast<size_t>(j)];
      seq.frames.push_back(std::move(e));
    }
    if (!ReportSequenceSelection("void", StrCat("sequence ", seq.info.id), sel, &notes_)) continue;
    seq.info.num_frames = static_cast<int64_t>(seq.frames.size());
    sequences_.push_back(std::move(seq));
  }
  RAYFUSION_CHECK(!sequences_.empty(), base.string(), ": no VOID sequence with usable frames in split ", opt.split_name,
                  WhatWasLeftOut(notes_));
}

const SequenceInfo& VoidReader::Sequence(int64_t sequence) const {
  return CheckedAt(sequences_, sequence, "void", "sequence").info;
}

Frame VoidReader::LoadFrame(int64_t sequence, int64_t frame) const {
  const VoidSequence& seq = CheckedAt(sequences_, sequence, "void", "sequence");
  const FrameEntry& e = CheckedAt(seq.frames, frame, "void", "frame", " in sequence " + seq.info.id);
  Frame f;
  f.sequence_id = seq.info.id;
  f.frame_id = e.stem;
  f.index = frame;
  f.rgb = ReadRgbImage(e.image);
  f.gt_depth_m = ReadDepthMetres(e.ground_truth, kVoidDepthUnitsPerMetre);
  CheckSameSize(f.rgb, e.image, f.gt_depth_m, e.ground_truth);
  f.sparse_depth_m = ReadDepthMetres(e.sparse_depth, kVoidDepthUnitsPerMetre);
  CheckSameSize(f.rgb, e.image, f.sparse_depth_m, e.sparse_depth);
  const cv::Mat valid = ReadValidityMask(e.validity_map);
  CheckSameSize(f.rgb, e.image, valid, e.validity_map);
  f.sparse_depth_m.setTo(0.0f, valid == 0);
  f.K = e.K;
  f.cam_to_world = e.cam_to_world;
  f.has_pose = true;
  return f;
}

}  // namespace rayfusion
