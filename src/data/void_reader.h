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

#include <cstdint>

#include "data/indexed_dataset.h"

namespace rayfusion {

// data.void.* (core/option_binder.h).
struct VoidOptions {
  int64_t density = 1500;  // sparse points of the variant: 150 | 500 | 1500
  void Bind(OptionBinder& b);
};

// The sequences of the split's list files and their frames (reads the lists, poses and K.txt files;
// decodes no image).
DatasetIndex ListVoid(const Config& cfg, Split split);
// Decodes one indexed frame: colour, ground truth, sparse depth masked by the validity map.
void LoadVoidImages(const IndexedSequence& sequence, const IndexedFrame& frame, Frame* f);

using VoidReader = IndexedReader<&ListVoid, &LoadVoidImages>;

}  // namespace rayfusion
