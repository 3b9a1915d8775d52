// Small valid datasets in every layout the readers take, written for the fuzz harness, each with the list of
// files its reader reads (what the harness mutates) and the config overrides that open it.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "fuzz_harness.h"

namespace rayfusion::fuzz {

struct FuzzDataset {
  std::string name;                    // "scannet", "void", ...
  fs::path pristine;                   // the valid files
  std::vector<std::string> overrides;  // config overrides that open it, except data.root
  std::vector<FileTarget> targets;     // every file its reader reads
};

// ScanNet layout from the synthetic generator: one scene of two frames (colour jpg, 16-bit depth png, 4x4
// pose), intrinsic_depth.txt and the split file.
FuzzDataset MakeScanNetDataset(const fs::path& dir);
// VOID: void_150/data/<seq>/{image,sparse_depth,validity_map,ground_truth,absolute_pose}, K.txt, the six lists.
FuzzDataset MakeVoidDataset(const fs::path& dir);
// KITTI depth completion (velodyne_raw, groundtruth) joined with raw colour, the three calibration files and
// OXTS packets; camera image_02.
FuzzDataset MakeKittiDataset(const fs::path& dir);
// A folder recording (K.txt, rgb/ png + jpg, sparse/, gt/) with poses.txt in the given format: "matrix"
// (flattened 4x4 per line), "tum" (t x y z qx qy qz qw) or "files" (poses/<stem>.txt). Only the matrix
// variant lists every file as a target; the other two list their pose files (the rest is the same).
FuzzDataset MakeFolderDataset(const fs::path& dir, const std::string& pose_format);
// TUM RGB-D: one sequence (data.root) of two 640x480 frames with the freiburg1 camera (rgb.txt, depth.txt, groundtruth.txt at 100 Hz).
FuzzDataset MakeTumDataset(const fs::path& dir);
// Microsoft 7-Scenes: one scene, sequence seq-01 of two frames (colour, depth, 4x4 pose) and TrainSplit.txt.
FuzzDataset MakeSevenScenesDataset(const fs::path& dir);

}  // namespace rayfusion::fuzz
