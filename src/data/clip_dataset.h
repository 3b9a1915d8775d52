// Training clips: windows of T consecutive frames over every sequence of a SequenceDataset, each loaded
// with the sparse input policy applied and ONE augmentation drawn for the whole clip (random crop, a
// horizontal flip that also mirrors K and every pose so reprojection between the clip's frames stays
// exact, colour jitter on RGB only). Evaluation streams whole sequences in order, unaugmented.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "data/frame.h"
#include "data/sequence_dataset.h"
#include "data/sparse_sampler.h"

namespace rayfusion {

class Config;
class OptionBinder;

struct ClipOptions {
  int64_t length = 3;      // frames per clip (T)
  int64_t stride = 1;      // frames between the starts of consecutive clips
  int crop_height_px = 0;  // random crop; 0 = none
  int crop_width_px = 0;
  bool crop_bottom = false;  // crops keep the image's bottom rows (KITTI: LiDAR and GT cover only them)
  bool hflip = true;          // flip a whole clip left-right with probability 1/2
  double color_jitter = 0.2;  // max relative brightness / contrast / saturation change; 0 = off
  // Sparse thinning of the fused frames (every frame of a clip after its first): with this probability a
  // frame keeps only `fused_sparse_keep` of its sparse samples. A network ignores an input the others make
  // redundant; with the current frame's samples sometimes scarce, the loss rewards taking depth from the
  // fused state (docs/history/real-data-ablations.md). 0 = off.
  double fused_sparse_drop = 0.0;
  double fused_sparse_keep = 0.2;  // share of the samples a thinned frame keeps, (0, 1]
  // Density augmentation: with probability `sparse_density_prob` a clip keeps a share s of every frame's
  // sparse samples, s log-uniform in [sparse_density_min, 1] and the same for the clip's frames, so that one
  // checkpoint serves the densities real sensors give frame to frame. sparse_density_min = 1: off.
  double sparse_density_min = 1.0;
  double sparse_density_prob = 1.0;

  // data.clip.* and data.augment.* (core/option_binder.h)
  void Bind(OptionBinder& b);
};

// The augmentation drawn once for a clip.
struct ClipAugmentation {
  int crop_x0_px = 0, crop_y0_px = 0;  // top-left of the crop in the source image
  int crop_width_px = 0, crop_height_px = 0;  // 0 = no crop
  bool hflip = false;
  double brightness = 1.0, contrast = 1.0, saturation = 1.0;  // multiplicative factors

  // Applies it to one frame: images and depth cropped/flipped by nearest (no depth interpolation), K
  // updated, the pose conjugated by the mirror when flipped. Throws naming the sizes when the crop does
  // not fit the frame.
  void Apply(Frame& frame) const;
};

struct ClipRef {
  int64_t sequence = 0;     // index into the dataset's sequences
  int64_t first_frame = 0;  // index of the clip's first frame in the sequence
};

class ClipDataset {
 public:
  // `dataset` must outlive this object.
  ClipDataset(const SequenceDataset& dataset, SparseSampler sampler, ClipOptions options);

  int64_t NumClips() const { return static_cast<int64_t>(clips_.size()); }
  const ClipRef& Clip(int64_t clip) const;
  const ClipOptions& options() const { return options_; }
  const SequenceDataset& dataset() const { return dataset_; }
  const SparseSampler& sampler() const { return sampler_; }
  // What the constructor left out and why (sequences without ground truth), also logged as warnings.
  const std::vector<std::string>& notes() const { return skipped_notes_; }

  // The augmentation LoadClip(clip, seed) draws, for a clip whose frames are width x height.
  ClipAugmentation DrawAugmentation(int64_t clip, uint64_t seed, int width_px, int height_px) const;

  // The clip's T frames, sparse policy applied (seeded by `seed`, the sequence and frame index), then the
  // clip's augmentation. Thread-safe.
  std::vector<Frame> LoadClip(int64_t clip, uint64_t seed) const;

 private:
  const SequenceDataset& dataset_;
  SparseSampler sampler_;
  ClipOptions options_;
  std::vector<ClipRef> clips_;
  std::vector<std::string> skipped_notes_;
};

// One frame for evaluation / inference: read, sparse policy applied (the eval options), no augmentation.
Frame LoadEvalFrame(const SequenceDataset& dataset, int64_t sequence, int64_t frame, const SparseSampler& sampler,
                    uint64_t seed);

}  // namespace rayfusion
