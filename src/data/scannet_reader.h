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

#include <filesystem>
#include <string>
#include <vector>

#include "data/sequence_dataset.h"

namespace rayfusion {

class ScanNetReader : public SequenceDataset {
 public:
  ScanNetReader(const Config& cfg, Split split);

  std::string Name() const override { return "scannet"; }
  int64_t NumSequences() const override { return static_cast<int64_t>(scenes_.size()); }
  const SequenceInfo& Sequence(int64_t sequence) const override;
  Frame LoadFrame(int64_t sequence, int64_t frame) const override;
  std::vector<std::string> Notes() const override { return notes_; }

 private:
  struct FrameEntry {
    std::string id;        // "<i>"
    std::string color_ext;  // ".jpg", ".jpeg" or ".png", as written
    Pose cam_to_world;
  };
  struct Scene {
    SequenceInfo info;
    std::filesystem::path dir;
    Intrinsics K_depth;     // at depth resolution
    cv::Size depth_size;    // from the first frame's png header; every depth must match it
    std::vector<FrameEntry> frames;
  };

  std::vector<Scene> scenes_;
  std::vector<std::string> notes_;
};

}  // namespace rayfusion
