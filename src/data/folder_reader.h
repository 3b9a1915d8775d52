// A user's own recording (../shared/docs/datasets.md, "A user's own data"):
//
//   <root>/K.txt                 3x3 intrinsics in pixels at the rgb resolution (required: never guessed)
//   <root>/rgb/<stem>.png|jpg    colour
//   <root>/sparse/<stem>.png     sparse depth, png value / data.folder.sparse_scale = metres, 0 = none
//   <root>/gt/<stem>.png         optional ground truth, value / data.folder.gt_scale = metres, 0 = invalid
//   <root>/poses.txt             optional camera-to-world poses, one frame a line, either 16 numbers (a
//                                flattened 4x4, row-major; 12 = 3x4 also accepted) or TUM
//                                `t x y z qx qy qz qw` (8 numbers; matched to the frames in order, the
//                                timestamp is not used); data.folder.pose_format = auto | matrix | tum
//   <root>/poses/<stem>.txt      or per-frame 4x4 (or 3x4) camera-to-world files instead of poses.txt
//
// Frames are the stems of rgb/, sparse/ and gt/, sorted naturally, paired with sparse/gt/poses by stem.
// One sequence (the folder); when <root> has no K.txt but sub-folders that do, each sub-folder is one
// sequence. The split is not used (a recording is what it is). Without poses every frame has has_pose =
// false (and the identity pose): frames then run single-view. A poses.txt count different from the frame
// count (the rgb files, or every stem) is an error naming the file. A frame missing its rgb, sparse, gt
// (when gt/ exists) or poses/ file, or whose pose is unreadable or invalid, is skipped, warned about and
// listed in Notes() unless data.bad_frame_policy=error, which makes it an error naming the file.
#pragma once

#include <string>

#include "data/indexed_dataset.h"

namespace rayfusion {

// data.folder.* (core/option_binder.h).
struct FolderOptions {
  double sparse_units_per_metre = 1000.0;  // data.folder.sparse_scale
  double gt_units_per_metre = 1000.0;      // data.folder.gt_scale
  std::string pose_format = "auto";        // data.folder.pose_format
  void Bind(OptionBinder& b);
};

// The recording(s) under data.root and their frames (reads K.txt, the poses and the folder listings;
// decodes no image).
DatasetIndex ListFolder(const Config& cfg, Split split);

using FolderReader = IndexedReader<&ListFolder, &LoadColourAndDepthPngs>;

}  // namespace rayfusion
