// A dataset is a list of sequences (ordered frames of one recording), read lazily frame by frame so
// that memory stays bounded whatever the dataset's size. Readers (scannet, void, kitti, folder, tum,
// sevenscenes) are registered by name in DatasetRegistry() and built from the config (data.name, data.root, splits).
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "core/registry.h"
#include "data/frame.h"

namespace rayfusion {

class Config;

enum class Split { kTrain, kVal, kTest };
const char* SplitName(Split split);
// "train" | "val" | "test"; anything else is an error listing them.
Split ParseSplit(const std::string& name);

struct SequenceInfo {
  std::string id;          // e.g. "scene0000_00", "void_1500/birthplace_of_internet", "2011_09_26_drive_0023_sync/image_02"
  int64_t num_frames = 0;  // frames that will be returned (after frame_step, caps and skipped frames)
  bool has_ground_truth = true;  // false: its frames carry no gt_depth_m (KITTI drives without groundtruth/)
};

class SequenceDataset {
 public:
  virtual ~SequenceDataset() = default;
  virtual std::string Name() const = 0;
  virtual int64_t NumSequences() const = 0;
  virtual const SequenceInfo& Sequence(int64_t sequence) const = 0;
  // Reads frame `frame` (0-based) of sequence `sequence`. Thread-safe (loader threads call it
  // concurrently). The sparse depth is the dataset's own; a reader may return an all-zero CV_32F map of
  // the frame's size (ScanNet has no sparse input), so consumers must not assume samples: the sparse
  // input policies (SparseSampler) are applied on top. Throws rayfusion::Error naming the file on bad
  // input (missing, truncated or corrupt image, wrong depth type or size).
  virtual Frame LoadFrame(int64_t sequence, int64_t frame) const = 0;
  // Human-readable notes gathered while indexing (e.g. "skipped 3 frames with invalid poses").
  virtual std::vector<std::string> Notes() const { return {}; }

  int64_t TotalFrames() const;
};

// The registry of readers. Built-ins are added explicitly inside this function.
const Registry<std::unique_ptr<SequenceDataset>, Split>& DatasetRegistry();

// Builds the reader named by data.name for `split` (rooted at data.root), wrapped in a ResizedDataset
// when data.resize is on (data/frame_resize.h), so every consumer gets frames at the resized size and K.
std::unique_ptr<SequenceDataset> BuildDataset(const Config& cfg, Split split);

}  // namespace rayfusion
