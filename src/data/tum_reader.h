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

#include <filesystem>
#include <string>
#include <vector>

#include "data/sequence_dataset.h"

namespace rayfusion {

struct ReaderOptions;

class TumReader : public SequenceDataset {
 public:
  TumReader(const Config& cfg, Split split);

  std::string Name() const override { return "tum"; }
  int64_t NumSequences() const override { return static_cast<int64_t>(sequences_.size()); }
  const SequenceInfo& Sequence(int64_t sequence) const override;
  Frame LoadFrame(int64_t sequence, int64_t frame) const override;
  std::vector<std::string> Notes() const override { return notes_; }

 private:
  struct FrameEntry {
    std::string id;  // the depth timestamp as written in depth.txt
    std::filesystem::path depth, rgb;
    Pose cam_to_world;
  };
  struct TumSequence {
    SequenceInfo info;
    Intrinsics K;
    std::string K_source;  // "data.tum.camera=fr1" or the K file, for error messages
    cv::Size size;         // of the first frame's depth png; every frame must match it
    bool has_poses = false;
    std::vector<FrameEntry> frames;
  };

  void IndexSequence(const std::filesystem::path& dir, const ReaderOptions& options);

  std::string camera_ = "auto";
  std::filesystem::path k_file_;
  double max_time_diff_s_ = 0.02;
  double max_pose_gap_s_ = 0.1;
  double depth_units_per_metre_ = 5000.0;
  std::vector<TumSequence> sequences_;
  std::vector<std::string> notes_;
};

}  // namespace rayfusion
