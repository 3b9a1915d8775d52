// The Microsoft 7-Scenes layout (Shotton et al. 2013; ../shared/docs/datasets.md):
//
//   <scene>/seq-XX/frame-XXXXXX.color.png   colour, 640x480, 8-bit
//   <scene>/seq-XX/frame-XXXXXX.depth.png   uint16 millimetres, 65535 = invalid (read as 0), 640x480
//   <scene>/seq-XX/frame-XXXXXX.pose.txt    4x4 camera-to-world, row-major, 4 lines
//   <scene>/TrainSplit.txt, TestSplit.txt   the split's sequences, lines "sequence1" (= seq-01), ...
//
// data.root is one scene folder (it holds seq-XX folders or the split files) or a folder of scenes. The split
// value picks the file: train -> TrainSplit.txt, test -> TestSplit.txt, empty -> every seq-XX of each scene
// (noted); 7-Scenes has no validation split (configs validate on test), so any other value is an error. A
// scene without the split file gives every seq-XX, with a warning and a note (as ScanNet without its split
// file). A split line that is not "sequence<N>" (or "seq-XX"), or names a folder that does not exist, is an
// error naming the file and line. The sequence id is "<scene>/seq-XX".
//
// K is the dataset's fixed one, fx = fy = 585, cx = 320, cy = 240 (the depth camera at 640x480); images of
// another size are errors naming the file. 7-Scenes depth is not registered to colour (two cameras; the
// offset is small and commonly ignored): the colour is used as recorded and Notes() says so. The frames are
// the frame names found in any of the .color.png, .depth.png and .pose.txt files; a frame missing one, or
// whose pose is unreadable, non-finite or not rigid, is skipped, warned about and listed in Notes()
// (data.bad_frame_policy=error makes it an error naming the file). 7-Scenes has no sparse input:
// sparse_depth_m is all zeros and the sparse policies sample from GT, as for ScanNet.
#pragma once

#include <opencv2/core.hpp>

#include "data/indexed_dataset.h"

namespace rayfusion {

// The split's seq-XX folders of the scene(s) under data.root and their frames (reads the split files,
// poses and two png headers a sequence; decodes no image).
DatasetIndex ListSevenScenes(const Config& cfg, Split split);
// Decodes one indexed frame: depth (uint16 mm, 65535 read as 0) and colour, both 640x480.
void LoadSevenScenesImages(const IndexedSequence& sequence, const IndexedFrame& frame, Frame* f);

// The fixed intrinsics and image size of 7-Scenes.
Intrinsics SevenScenesIntrinsics();
inline cv::Size SevenScenesImageSize() { return cv::Size(640, 480); }

using SevenScenesReader = IndexedReader<&ListSevenScenes, &LoadSevenScenesImages>;

}  // namespace rayfusion
