#include "data/indexed_dataset.h"

#include <algorithm>

#include <spdlog/spdlog.h>

#include <utility>

#include "core/error.h"
#include "core/file_util.h"

namespace rayfusion {

namespace fs = std::filesystem;

namespace {

// "<dataset>: <what> <index> out of range [0, <n>)<where>" unless 0 <= index < n.
void CheckIndex(int64_t index, size_t n, const std::string& dataset, const char* what, const std::string& where) {
  RAYFUSION_CHECK(index >= 0 && index < static_cast<int64_t>(n), dataset, ": ", what, " ", index, " out of range [0, ",
                  n, ")", where);
}

}  // namespace

DatasetIndex::DatasetIndex(std::string dataset, std::string sequence_noun, ReaderOptions options)
    : dataset_(std::move(dataset)), sequence_noun_(std::move(sequence_noun)), options_(std::move(options)) {}

const IndexedSequence& DatasetIndex::SequenceAt(int64_t sequence) const {
  CheckIndex(sequence, sequences_.size(), dataset_, "sequence", "");
  return sequences_[static_cast<size_t>(sequence)];
}

const IndexedFrame& DatasetIndex::FrameAt(int64_t sequence, int64_t frame) const {
  const IndexedSequence& seq = SequenceAt(sequence);
  CheckIndex(frame, seq.frames.size(), dataset_, "frame", StrCat(" in ", Where(seq.info.id)));
  return seq.frames[static_cast<size_t>(frame)];
}

const fs::path& DatasetIndex::Root(const std::string& what) const {
  RAYFUSION_CHECK(fs::is_directory(options_.root), options_.root.string(), ": ", what, " does not exist (data.root)");
  return options_.root;
}

std::string DatasetIndex::Where(const std::string& sequence_id) const { return StrCat(sequence_noun_, " ", sequence_id); }

void DatasetIndex::Note(const std::string& note) { notes_.push_back(note); }

void DatasetIndex::Warn(const std::string& note) {
  spdlog::warn("{}: {}", dataset_, note);
  notes_.push_back(note);
}

std::vector<std::string> DatasetIndex::SplitSequences(const std::vector<std::string>& available, const std::string& what,
                                                      const fs::path& where,
                                                      const std::function<std::string(const std::string&)>& why_unusable) {
  const fs::path split_file = options_.root / options_.split_name;
  // A missing split file falls back to every sequence (with a warning); something else at its path (a
  // folder) is a mistake to name, not a file to pass over.
  RAYFUSION_CHECK(options_.split_name.empty() || !fs::exists(split_file) || fs::is_regular_file(split_file),
                  split_file.string(), " (", options_.split_key, "=", options_.split_name, ") is not a file");
  if (!options_.split_name.empty() && fs::is_regular_file(split_file)) {
    std::vector<std::string> names;
    for (const TextLine& line : ReadTextLines(split_file)) {
      const std::string why = why_unusable(line.text);
      RAYFUSION_CHECK(why.empty(), split_file.string(), ":", line.number, " names ", what, " '", line.text, "' but ", why);
      names.push_back(line.text);
    }
    RAYFUSION_CHECK(!names.empty(), split_file.string(), ": split file lists no ", what, "s");
    return names;
  }
  RAYFUSION_CHECK(!available.empty(), where.string(), ": no ", what, " folders");
  if (options_.split_name.empty()) {  // asked for: every one (e.g. one recording split by data.<split>_frames)
    Note(StrCat(options_.split_key, " is empty: using all ", available.size(), " ", what, "s under ", where.string()));
  } else {
    Warn(StrCat("split file ", split_file.string(), " (", options_.split_key, "=", options_.split_name,
                ") does not exist: using all ", available.size(), " ", what, "s under ", where.string()));
  }
  return available;
}

size_t DatasetIndex::SequencesToList(size_t candidates) const {
  const int64_t max = options_.max_sequences;
  return max > 0 && static_cast<int64_t>(candidates) > max ? static_cast<size_t>(max) : candidates;
}

bool DatasetIndex::Full() const { return options_.max_sequences > 0 && NumSequences() >= options_.max_sequences; }

FrameSelection DatasetIndex::SelectFrames(int64_t num_candidates,
                                          const std::function<std::string(int64_t)>& why_invalid) const {
  return rayfusion::SelectFrames(num_candidates, options_, why_invalid);
}

bool DatasetIndex::AddSequence(IndexedSequence sequence, const FrameSelection& selection,
                               const std::function<void(IndexedSequence&)>& check_kept) {
  RAYFUSION_CHECK(sequence.frames.size() == selection.kept.size(), dataset_, ": ", Where(sequence.info.id), " lists ",
                  sequence.frames.size(), " frames but ", selection.kept.size(), " were selected");
  const std::string where = Where(sequence.info.id);
  if (selection.num_skipped > 0) {
    // Frames past SelectFrames' per-frame warnings would otherwise only be counted in the note.
    const std::string note = SkippedFramesNote(where, selection);
    if (selection.num_skipped > FrameSelection::kMaxWarnedSkips) {
      Warn(note);
    } else {
      Note(note);
    }
  }
  if (sequence.frames.empty()) {
    Warn(StrCat(where, ": no usable frame, dropped"));
    return false;
  }
  if (check_kept) check_kept(sequence);
  sequence.info.num_frames = static_cast<int64_t>(sequence.frames.size());
  sequence.info.has_ground_truth = std::any_of(sequence.frames.begin(), sequence.frames.end(),
                                               [](const IndexedFrame& f) { return !f.gt_depth.empty(); });
  sequences_.push_back(std::move(sequence));
  return true;
}

void DatasetIndex::CheckNotEmpty(const std::string& message) const {
  RAYFUSION_CHECK(!sequences_.empty(), message, WhatWasLeftOut(notes_));
}

void LoadColourAndDepthPngs(const IndexedSequence& sequence, const IndexedFrame& frame, Frame* f) {
  f->rgb = ReadRgbImageOfSize(frame.rgb, ReadPngSize(frame.sparse_depth), frame.sparse_depth);
  f->sparse_depth_m = ReadDepthMetresOfSize(frame.sparse_depth, sequence.sparse_units_per_metre, f->rgb, frame.rgb);
  if (!frame.gt_depth.empty())
    f->gt_depth_m = ReadDepthMetresOfSize(frame.gt_depth, sequence.gt_units_per_metre, f->rgb, frame.rgb);
}

IndexedSequenceDataset::IndexedSequenceDataset(DatasetIndex index, IndexedFrameLoader load)
    : index_(std::move(index)), load_(load) {
  RAYFUSION_CHECK(load_ != nullptr, index_.dataset(), ": no frame loader");
}

Frame IndexedSequenceDataset::LoadFrame(int64_t sequence, int64_t frame) const {
  const IndexedFrame& entry = index_.FrameAt(sequence, frame);
  const IndexedSequence& seq = index_.SequenceAt(sequence);
  Frame f;
  f.sequence_id = seq.info.id;
  f.frame_id = entry.id;
  f.index = frame;
  f.K = entry.K;
  f.cam_to_world = entry.cam_to_world;
  f.has_pose = entry.has_pose;
  load_(seq, entry, &f);
  if (f.sparse_depth_m.empty()) f.sparse_depth_m = cv::Mat::zeros(f.rgb.size(), CV_32F);
  return f;
}

}  // namespace rayfusion
