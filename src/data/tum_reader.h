// The TUM RGB-D benchmark layout (Sturm et al. 2012; ../shared/docs/datasets.md):
//
//   <seq>/rgb.txt           "timestamp filename" lines ('#' comments), e.g. "1305031102.175304 rgb/1305031102.175304.png"
//   <seq>/depth.txt         the same for depth/<timestamp>.png: uint16, value / data.tum.depth_scale (5000) = metres, 0 = invalid
//   <seq>/groundtruth.txt   "timestamp tx ty tz qx qy qz qw" lines, camera-to-world (optional: without it
//                           every frame has has_pose = false, as the folder reader)
//
// The frames are the lines of depth.txt, in file order (timestamps must increase in each file). Each depth
// frame is paired with a colour frame as the benchmark's associate.py does: among all (depth, colour) pairs
// less than data.tum.max_time_diff_s (0.02 s) apart, the closest pairs are taken first and each colour frame
// goes to one depth frame at most. The pose is interpolated to the depth timestamp between the two
// groundtruth entries around it (linear in translation, slerp in rotation; an entry at exactly that time is
// used as is). A depth frame that cannot be used (its depth or colour file missing, no colour frame close
// enough, no groundtruth entry on one side, the two more than data.tum.max_pose_gap_s apart, or one of them
// non-finite or not a unit quaternion) is skipped, warned about and listed in Notes() naming the file (and
// the groundtruth line); data.bad_frame_policy=error makes it an error. Lines that cannot be parsed, and
// timestamps out of order, are errors naming the file and line.
//
// K: data.tum.k_file (a 3x3 K.txt at the images' resolution) or data.tum.camera (fr1 | fr2 | fr3 | ros, the
// published values at 640x480, lens distortion not modelled; auto: from "freiburg1/2/3" in the sequence
// folder's name). Depth is registered to colour, so colour and depth have the same size and K; a preset
// camera requires 640x480. TUM has no sparse input: sparse_depth_m is all zeros and the sparse policies
// sample from GT, as for ScanNet.
//
// data.root is one sequence folder (it holds rgb.txt; the split is not used: split one recording in time
// with data.<split>_frames) or a folder of sequences (sub-folders holding rgb.txt), whose split file
// <root>/<data.<split>_split> lists sequence folders one a line, as ScanNet's does (absent: every sequence,
// with a note). The sequence id is the folder's name.
#pragma once

#include <string>

#include "data/indexed_dataset.h"

namespace rayfusion {

// data.tum.* (core/option_binder.h).
struct TumOptions {
  std::string camera = "auto";            // data.tum.camera
  std::string k_file;                     // data.tum.k_file
  double max_time_diff_s = 0.02;          // data.tum.max_time_diff_s
  double max_pose_gap_s = 0.1;            // data.tum.max_pose_gap_s
  double depth_units_per_metre = 5000.0;  // data.tum.depth_scale
  void Bind(OptionBinder& b);
};

// The sequence(s) under data.root and their frames: association, interpolated poses, intrinsics (reads the
// text files and one depth png header a sequence; decodes no image).
DatasetIndex ListTum(const Config& cfg, Split split);
// Decodes one indexed frame: depth (uint16, the sequence's size) and the colour registered to it.
void LoadTumImages(const IndexedSequence& sequence, const IndexedFrame& frame, Frame* f);

using TumReader = IndexedReader<&ListTum, &LoadTumImages>;

}  // namespace rayfusion
