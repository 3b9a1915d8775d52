// The skeleton every dataset reader shares (scannet, void, kitti, folder, tum, sevenscenes).
//
// Why it exists: the six readers used to repeat one skeleton (the same members, the same bounds check and
// opening of LoadFrame, the same pairs of "warn through spdlog, then push the note") and their constructors
// did all the indexing. Here a reader is two functions instead:
//   - a listing function (`DatasetIndex ListScanNet(cfg, split)`) that finds the sequences, their frames and
//     each frame's files and pose, and notes what it left out; it decodes no image (it may read text files
//     and png headers), so it is cheap and testable on its own;
//   - a loader (an IndexedFrameLoader, below) that decodes one indexed frame's files.
// DatasetIndex is what listing found and the one place a reader's notes are made (Note, Warn, and the
// skip-and-note of AddSequence). IndexedSequenceDataset joins an index and a loader into a SequenceDataset:
// it checks LoadFrame's bounds (an error naming the dataset, the sequence and the valid range) and fills
// the frame's ids, K and pose from the index before the loader reads the images.
#pragma once

#include <opencv2/core.hpp>

#include <cstdint>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include "data/reader_io.h"
#include "data/sequence_dataset.h"
#include "geometry/intrinsics.h"
#include "geometry/pose.h"

namespace rayfusion {

class OptionBinder;  // the readers' own keys (data.<reader>.*) bind next to each reader

// One frame as listing found it: the files LoadFrame reads and what is known without reading them.
struct IndexedFrame {
  std::string id;                        // the dataset's frame name (Frame::frame_id)
  std::filesystem::path rgb;             // colour image
  std::filesystem::path gt_depth;        // ground-truth depth image; empty: the dataset has none here
  std::filesystem::path sparse_depth;    // sparse depth image; empty: none (LoadFrame returns all zeros)
  std::filesystem::path validity_map;    // validity map of the sparse depth (VOID); empty: none
  Intrinsics K;                          // pixels, at the resolution of the rgb LoadFrame returns
  Pose cam_to_world;                     // metres; the identity where has_pose is false
  bool has_pose = true;
};

// One sequence as listing found it.
struct IndexedSequence {
  SequenceInfo info;                     // num_frames is set by DatasetIndex::AddSequence
  std::vector<IndexedFrame> frames;      // in the order LoadFrame returns them
  double gt_units_per_metre = 1000.0;    // depth png value / this = metres
  double sparse_units_per_metre = 1000.0;
  cv::Size depth_size;                   // the size every frame's depth must have (empty: not checked)
  std::string K_source;                  // where K came from (a file, a config key), for error messages
};

// What listing a dataset found: its sequences with their frames, and the notes on what was left out or how
// something was decided. The notes are made here only: Note records one, Warn also logs it, AddSequence
// notes a sequence's skipped frames and drops a sequence without frames.
class DatasetIndex {
 public:
  // `dataset` is the registry name ("scannet"), which starts warnings and errors; `sequence_noun` what the
  // dataset calls a sequence ("scene", "sequence", "recording"), for notes and errors; `options` the data.*
  // keys the listing honours.
  DatasetIndex(std::string dataset, std::string sequence_noun, ReaderOptions options);

  const std::string& dataset() const { return dataset_; }
  const ReaderOptions& options() const { return options_; }
  const std::vector<IndexedSequence>& sequences() const { return sequences_; }
  const std::vector<std::string>& notes() const { return notes_; }
  int64_t NumSequences() const { return static_cast<int64_t>(sequences_.size()); }
  // Bounds-checked: "<dataset>: sequence 5 out of range [0, 2)",
  // "<dataset>: frame 9 out of range [0, 3) in <noun> <id>".
  const IndexedSequence& SequenceAt(int64_t sequence) const;
  const IndexedFrame& FrameAt(int64_t sequence, int64_t frame) const;

  // --- Listing ---
  // data.root, which must be a folder: else "<root>: <what> does not exist (data.root)" (`what` names it,
  // e.g. "ScanNet root").
  const std::filesystem::path& Root(const std::string& what) const;
  // "<noun> <id>" ("scene scene0000_00"): how notes and errors name a sequence.
  std::string Where(const std::string& sequence_id) const;
  // Records a note without a warning (what was decided: "poses from oxts").
  void Note(const std::string& note);
  // Warns "<dataset>: <note>" through spdlog and records the note (something was left out or replaced).
  void Warn(const std::string& note);

  // The sequences of the split, for datasets whose root holds several (ScanNet scenes, TUM sequences): the
  // names listed one a line in the split file <root>/<data.<split>_split> (each must pass `why_unusable`,
  // which gives a reason naming the folder or ""; an unusable one is an error naming the split file and its
  // line), or, when the value is empty or names no file, every one of `available` with a note saying so
  // (warned when a file was named but is absent). `what` is the singular noun ("scene"), `where` the folder
  // that holds them.
  std::vector<std::string> SplitSequences(const std::vector<std::string>& available, const std::string& what,
                                          const std::filesystem::path& where,
                                          const std::function<std::string(const std::string&)>& why_unusable);
  // How many of `candidates` sequences to list: all, or data.max_sequences.
  size_t SequencesToList(size_t candidates) const;
  // Whether data.max_sequences sequences have been added (for listings that cap as they go).
  bool Full() const;
  // reader_io's SelectFrames with this index's options.
  FrameSelection SelectFrames(int64_t num_candidates, const std::function<std::string(int64_t)>& why_invalid) const;

  // The skip-and-note of one sequence: notes its skipped frames ("<noun> <id>: skipped 2 frames: ..."; warned
  // too when SelectFrames warned about fewer than were skipped); without frames, warns and notes
  // "<noun> <id>: no usable frame, dropped" and returns false. Otherwise `check_kept` (when given) checks
  // or completes the sequence (e.g. its first frame's png header), and the sequence is added with
  // num_frames set. `sequence.frames` are those of `selection.kept`, in order.
  bool AddSequence(IndexedSequence sequence, const FrameSelection& selection,
                   const std::function<void(IndexedSequence&)>& check_kept = nullptr);
  // Throws `message` followed by what the notes say was left out, when no sequence was added.
  void CheckNotEmpty(const std::string& message) const;

 private:
  std::string dataset_;
  std::string sequence_noun_;
  ReaderOptions options_;
  std::vector<IndexedSequence> sequences_;
  std::vector<std::string> notes_;
};

// Reads the images of one indexed frame into *f (rgb, gt_depth_m, sparse_depth_m; a sparse map left empty
// becomes all zeros of the rgb's size). The ids, index, K and pose are set before it runs. Throws
// rayfusion::Error naming the file on bad input.
using IndexedFrameLoader = void (*)(const IndexedSequence& sequence, const IndexedFrame& frame, Frame* f);

// The loader of datasets whose frames are a colour image with depth pngs of its size (KITTI, a user's
// folder): rgb, then sparse_depth (sparse_units_per_metre), then gt_depth when the frame has one.
void LoadColourAndDepthPngs(const IndexedSequence& sequence, const IndexedFrame& frame, Frame* f);

// A SequenceDataset over an index (what each reader is, through IndexedReader below).
class IndexedSequenceDataset : public SequenceDataset {
 public:
  IndexedSequenceDataset(DatasetIndex index, IndexedFrameLoader load);

  std::string Name() const final { return index_.dataset(); }
  int64_t NumSequences() const final { return index_.NumSequences(); }
  const SequenceInfo& Sequence(int64_t sequence) const final { return index_.SequenceAt(sequence).info; }
  // Bounds check, the frame's ids, K and pose from the index, then the loader. Thread-safe: the index is
  // not changed after construction.
  Frame LoadFrame(int64_t sequence, int64_t frame) const final;
  std::vector<std::string> Notes() const final { return index_.notes(); }

  const DatasetIndex& Index() const { return index_; }

 private:
  DatasetIndex index_;
  IndexedFrameLoader load_;
};

// A reader: its listing function and its loader joined. Each reader's header declares the two and names
// the reader, `using ScanNetReader = IndexedReader<&ListScanNet, &LoadScanNetImages>;`, which the dataset
// registry (sequence_dataset.cc) constructs as `ScanNetReader(cfg, split)`.
template <DatasetIndex (*kList)(const Config& cfg, Split split), IndexedFrameLoader kLoad>
class IndexedReader final : public IndexedSequenceDataset {
 public:
  IndexedReader(const Config& cfg, Split split) : IndexedSequenceDataset(kList(cfg, split), kLoad) {}
};

}  // namespace rayfusion
