// ScanNetV2 frames as exported from .sens by ScanNet's SensReader (../shared/docs/datasets.md):
//
//   <root>/scans/<scene>/color/<i>.jpg (or .png)   colour, any size (ScanNet: 1296x968)
//   <root>/scans/<scene>/depth/<i>.png             uint16 millimetres, 0 = invalid (ScanNet: 640x480)
//   <root>/scans/<scene>/pose/<i>.txt              4x4 camera-to-world; -inf/nan in some frames
//   <root>/scans/<scene>/intrinsic/intrinsic_depth.txt (4x4; the K returned), intrinsic_color.txt
//   <root>/<split file>                            one scene id a line (data.<split>_split names it)
//
// Scenes come from the split file; when it is absent every scene under <root>/scans is used (a warning
// says so; the real sample and user exports have no split files). Frames are sorted numerically. Colour is
// resized to the depth resolution (INTER_AREA) and paired with intrinsic_depth. The frames are the stems
// found in any of depth/, color/ and pose/; a frame missing one of its three files, or whose pose is
// unreadable, non-finite or not rigid, is skipped, warned about and listed in Notes()
// (data.bad_frame_policy=error makes it an error naming the file). ScanNet has no sparse input:
// sparse_depth_m is all zeros, and the sparse policies sample from GT.
// Poses are read when indexing (they decide which frames exist); images only in LoadFrame.
#pragma once

#include "data/indexed_dataset.h"

namespace rayfusion {

// The scenes of `split` and their frames (reads the split file, poses, intrinsic_depth.txt and one depth
// png header a scene; decodes no image).
DatasetIndex ListScanNet(const Config& cfg, Split split);
// Decodes one indexed frame: depth (uint16 mm, the scene's size) and colour resized to it.
void LoadScanNetImages(const IndexedSequence& sequence, const IndexedFrame& frame, Frame* f);

using ScanNetReader = IndexedReader<&ListScanNet, &LoadScanNetImages>;

}  // namespace rayfusion
