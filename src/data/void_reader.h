// VOID (Wong et al.; void_150 / void_500 / void_1500), ../shared/docs/datasets.md:
//
//   <root>/void_<N>/{train,test}_{image,sparse_depth,validity_map,ground_truth,absolute_pose,intrinsics}.txt
//   <root>/void_<N>/data/<seq>/{image,sparse_depth,validity_map,ground_truth,absolute_pose}/<t>.{png,txt}
//   <root>/void_<N>/data/<seq>/K.txt (3x3)
//
// N = data.void.density; the split value (data.<split>_split) must be "train" or "test" (VOID has no
// validation split; configs/void.yaml validates on test). List paths are relative to <root>; line i of
// every list is the same frame. Lines are grouped into sequences by their data/<seq>/ folder, in order of
// first appearance, frames in list order. Depth pngs are metres x 256 (16-bit; 32-bit single-channel
// accepted); the sparse depth is masked by validity_map > 0. Poses (3x4 or 4x4 camera-to-world) are read
// when indexing. A frame whose listed file does not exist, or whose pose is unreadable, non-finite or not
// rigid, is skipped, warned about and listed in Notes() (naming the file and the list line) unless
// data.bad_frame_policy=error, which makes it an error.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "data/sequence_dataset.h"

namespace rayfusion {

class VoidReader : public SequenceDataset {
 public:
  VoidReader(const Config& cfg, Split split);

  std::string Name() const override { return "void"; }
  int64_t NumSequences() const override { return static_cast<int64_t>(sequences_.size()); }
  const SequenceInfo& Sequence(int64_t sequence) const override;
  Frame LoadFrame(int64_t sequence, int64_t frame) const override;
  std::vector<std::string> Notes() const override { return notes_; }

 private:
  struct FrameEntry {
    std::string stem;
    std::filesystem::path image, sparse_depth, validity_map, ground_truth;
    Intrinsics K;
    Pose cam_to_world;
  };
  struct VoidSequence {
    SequenceInfo info;
    std::vector<FrameEntry> frames;
  };

  std::vector<VoidSequence> sequences_;
  std::vector<std::string> notes_;
};

}  // namespace rayfusion
