// Sparse input policies: which depth samples the model sees. The paper's ScanNet protocol keeps 300 random
// valid ground-truth pixels per frame; VOID and KITTI bring their own sparse maps; densities and LiDAR-like
// scanlines let a user probe other sensors; keypoints mimic a VIO front end (real VOID points sit on image
// corners, on texture). Every random choice is seeded by (seed, sequence id, frame
// index) so a frame gets the same samples in any thread, in any order, on any run.
#pragma once

#include <cstdint>
#include <string>

#include "data/frame.h"
#include "data/seeded_random.h"

namespace rayfusion {

class Config;
class OptionBinder;

enum class SparsePolicy { kDataset, kRandomPoints, kDensity, kScanlines, kKeypoints };
const char* SparsePolicyName(SparsePolicy policy);
// Parses "dataset" | "random_points" | "density" | "scanlines" | "keypoints"; `key` names the option in errors.
SparsePolicy ParseSparsePolicy(const std::string& name, const std::string& key);

struct SparseSamplerOptions {
  SparsePolicy policy = SparsePolicy::kRandomPoints;
  int64_t num_points = 300;          // random_points, keypoints: samples per frame
  double density_percent = 1.0;      // density: percent of valid GT pixels kept, (0, 100]
  int64_t num_lines = 64;            // scanlines: beams (image rows) per frame
  double line_keep_fraction = 0.25;  // scanlines: fraction of valid pixels kept along each beam, (0, 1]
  double keypoint_min_distance_px = 8.0;  // keypoints: no two corners closer than this, pixels
  double keypoint_quality = 0.01;         // keypoints: corner response threshold, relative to the frame's best
  // After the policy, every frame keeps this share of its samples (chosen uniformly, seeded like the policy):
  // evaluation at a fraction of a sensor's own points (data.eval_sparse.keep_share). 1 = all.
  double keep_share = 1.0;

  // data.sparse.* (core/option_binder.h): the training options.
  void Bind(OptionBinder& b);
  // Training options from data.sparse.*; with `eval`, data.eval_sparse.* (EvalSparseOptions): policy `same`
  // then copies the training options unchanged, an explicit policy takes eval_sparse.num_points /
  // density_percent (the scanline and keypoint shapes have no eval keys and come from data.sparse);
  // eval_sparse.keep_share applies whatever the policy.
  static SparseSamplerOptions FromConfig(const Config& cfg, bool eval);
  std::string ToString() const;

 private:
  std::string PolicyString() const;
};

// data.eval_sparse.*: the sparse input at evaluation (SparseSamplerOptions::FromConfig with `eval`).
struct EvalSparseOptions {
  std::string policy = "same";    // same (as data.sparse) or a SparsePolicyName
  int64_t num_points = 300;       // random_points
  double density_percent = 1.0;   // density
  double keep_share = 1.0;        // share of the policy's samples kept, (0, 1]: e.g. 0.1 of KITTI's LiDAR points
  void Bind(OptionBinder& b);
};

class SparseSampler {
 public:
  explicit SparseSampler(SparseSamplerOptions options);

  // Replaces frame.sparse_depth_m by the policy's samples (metres, 0 = none), taken from frame.gt_depth_m
  // for every policy but `dataset`. Throws rayfusion::Error naming the frame when the policy needs ground
  // truth and the frame has none, or when the result would hold no sample at all.
  void Apply(Frame& frame, uint64_t seed) const;

  const SparseSamplerOptions& options() const { return options_; }

 private:
  void ApplyPolicy(Frame& frame, uint64_t seed) const;
  SparseSamplerOptions options_;
};

// A map holding round(share * n) of the n valid (positive, finite) pixels of `depth_m` (CV_32F, continuous),
// at least one when there is any, chosen uniformly with `rng`; 0 elsewhere. The `density` policy applies it
// to the ground truth, the clip augmentation to a sparse map (data.augment.fused_sparse_drop).
cv::Mat KeepShareOfValidPixels(const cv::Mat& depth_m, double share, SplitMix64& rng);

// "sequence 'scene0000_00' frame 12 (id 12)" for error messages.
std::string DescribeFrame(const Frame& frame);

}  // namespace rayfusion
