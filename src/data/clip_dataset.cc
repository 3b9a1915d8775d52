#include "data/clip_dataset.h"

#include <opencv2/imgproc.hpp>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <cmath>

#include "core/config.h"
#include "core/error.h"
#include "core/option_binder.h"

namespace rayfusion {

void ClipOptions::Bind(OptionBinder& b) {
  b.Int("data.clip.length", &length, "frames per training clip (T)", 1, 1000);
  b.Int("data.clip.stride", &stride, "frames between the starts of consecutive training clips", 1, 100000);
  b.Int("data.augment.crop_height", &crop_height_px, "random crop height in pixels (0 = no crop; paper: 384 ScanNet/VOID, 240 KITTI)", 0, 100000);
  b.Int("data.augment.crop_width", &crop_width_px, "random crop width in pixels (0 = no crop; paper: 512 ScanNet/VOID, 1216 KITTI)", 0, 100000);
  b.Enum("data.augment.crop_rows", &crop_bottom,
         "which rows a random crop takes: random, or bottom (the last crop_height rows; KITTI's LiDAR and ground "
         "truth cover only the lower two thirds of the image)",
         {{"random", false}, {"bottom", true}});
  b.Bool("data.augment.hflip", &hflip, "random horizontal flip of a whole clip (pose conjugated by the mirror)");
  b.Real("data.augment.color_jitter", &color_jitter, "max relative brightness/contrast/saturation change (0 = off)", 0.0, 1.0);
  b.Real("data.augment.fused_sparse_drop", &fused_sparse_drop,
         "probability that a fused frame (a clip's frames after the first) keeps only fused_sparse_keep of its "
         "sparse samples, so that training rewards depth taken from the fused state (0 = off)", 0.0, 1.0);
  b.Real("data.augment.fused_sparse_keep", &fused_sparse_keep, "share of its sparse samples a thinned fused frame keeps", 1e-6, 1.0);
  b.Real("data.augment.sparse_density_min", &sparse_density_min,
         "density augmentation: a clip keeps a share of its sparse samples drawn log-uniformly in [this, 1], the "
         "same share for all its frames (1 = off; 0.1 = down to a tenth of the sparse input)", 1e-4, 1.0);
  b.Real("data.augment.sparse_density_prob", &sparse_density_prob,
         "density augmentation: probability that a clip is thinned (the others keep all their samples)", 0.0, 1.0);
}

namespace {

void CropFlip(cv::Mat& image, const ClipAugmentation& a) {
  if (image.empty()) return;
  if (a.crop_width_px > 0) image = image(cv::Rect(a.crop_x0_px, a.crop_y0_px, a.crop_width_px, a.crop_height_px)).clone();
  if (a.hflip) {
    cv::Mat flipped;
    cv::flip(image, flipped, 1);
    image = flipped;
  }
}

// Brightness, contrast (about the mean grey level) and saturation (about each pixel's grey), in that order.
void ColorJitter(cv::Mat& rgb, double brightness, double contrast, double saturation) {
  cv::Mat f;
  rgb.convertTo(f, CV_32FC3, brightness / 255.0);
  cv::Mat gray;
  cv::cvtColor(f, gray, cv::COLOR_RGB2GRAY);
  const double mean = cv::mean(gray)[0];
  f = (f - cv::Scalar::all(mean)) * contrast + cv::Scalar::all(mean);
  cv::cvtColor(f, gray, cv::COLOR_RGB2GRAY);
  cv::Mat gray3;
  cv::cvtColor(gray, gray3, cv::COLOR_GRAY2RGB);
  f = gray3 + (f - gray3) * saturation;
  f.convertTo(rgb, CV_8UC3, 255.0);  // saturates to [0, 255]
}

}  // namespace

void ClipAugmentation::Apply(Frame& frame) const {
  if (crop_width_px > 0) {
    RAYFUSION_CHECK(crop_x0_px >= 0 && crop_y0_px >= 0 && crop_x0_px + crop_width_px <= frame.width() &&
                        crop_y0_px + crop_height_px <= frame.height(),
                    DescribeFrame(frame), ": crop ", crop_width_px, "x", crop_height_px, " at (", crop_x0_px, ", ",
                    crop_y0_px, ") does not fit the ", frame.width(), "x", frame.height(), " image");
  }
  const int width_after_crop = crop_width_px > 0 ? crop_width_px : frame.width();
  CropFlip(frame.rgb, *this);
  CropFlip(frame.sparse_depth_m, *this);
  CropFlip(frame.gt_depth_m, *this);
  if (crop_width_px > 0) frame.K = frame.K.Cropped(crop_x0_px, crop_y0_px);
  if (hflip) {
    frame.K = frame.K.FlippedHorizontally(width_after_crop);
    frame.cam_to_world = frame.cam_to_world.MirroredX();
  }
  if (brightness != 1.0 || contrast != 1.0 || saturation != 1.0) ColorJitter(frame.rgb, brightness, contrast, saturation);
}

ClipDataset::ClipDataset(const SequenceDataset& dataset, SparseSampler sampler, ClipOptions options)
    : dataset_(dataset), sampler_(std::move(sampler)), options_(options) {
  RAYFUSION_CHECK(options_.length >= 1, "data.clip.length must be >= 1, got ", options_.length);
  RAYFUSION_CHECK(options_.fused_sparse_keep > 0.0 && options_.fused_sparse_keep <= 1.0,
                  "data.augment.fused_sparse_keep must be in (0, 1], got ", options_.fused_sparse_keep);
  RAYFUSION_CHECK(options_.stride >= 1, "data.clip.stride must be >= 1, got ", options_.stride);
  RAYFUSION_CHECK(options_.sparse_density_min > 0.0 && options_.sparse_density_min <= 1.0,
                  "data.augment.sparse_density_min must be in (0, 1], got ", options_.sparse_density_min);
  RAYFUSION_CHECK(options_.sparse_density_prob >= 0.0 && options_.sparse_density_prob <= 1.0,
                  "data.augment.sparse_density_prob must be in [0, 1], got ", options_.sparse_density_prob);
  RAYFUSION_CHECK((options_.crop_width_px > 0) == (options_.crop_height_px > 0),
                  "data.augment.crop_height and crop_width must both be 0 (no crop) or both positive, got ",
                  options_.crop_height_px, " and ", options_.crop_width_px);
  int64_t too_short = 0;
  std::vector<std::string> without_gt;
  for (int64_t s = 0; s < dataset_.NumSequences(); ++s) {
    if (!dataset_.Sequence(s).has_ground_truth) {
      without_gt.push_back(dataset_.Sequence(s).id);
      continue;
    }
    const int64_t n = dataset_.Sequence(s).num_frames;
    if (n < options_.length) {
      ++too_short;
      continue;
    }
    for (int64_t start = 0; start + options_.length <= n; start += options_.stride) clips_.push_back({s, start});
  }
  if (!without_gt.empty()) {
    std::string names;
    for (const std::string& id : without_gt) names += (names.empty() ? "" : ", ") + id;
    skipped_notes_.push_back(StrCat(dataset_.Name(), ": ", without_gt.size(), " of ", dataset_.NumSequences(),
                                    " training sequences have no ground truth and are not trained on (they remain "
                                    "usable for inference and for evaluation without metrics): ", names));
    spdlog::warn("{}", skipped_notes_.back());
    RAYFUSION_CHECK(without_gt.size() < static_cast<size_t>(dataset_.NumSequences()), dataset_.Name(),
                    ": no training sequence has ground truth (", names,
                    "); training needs it for the loss: point data.train_split at drives with a groundtruth/ folder");
  }
  if (too_short > 0)
    spdlog::warn("{}: {} of {} sequences are shorter than data.clip.length={} frames and give no clip", dataset_.Name(),
                 too_short, dataset_.NumSequences(), options_.length);
}

const ClipRef& ClipDataset::Clip(int64_t clip) const {
  RAYFUSION_CHECK(clip >= 0 && clip < NumClips(), "clip index ", clip, " out of range [0, ", NumClips(), ")");
  return clips_[clip];
}

ClipAugmentation ClipDataset::DrawAugmentation(int64_t clip, uint64_t seed, int width_px, int height_px) const {
  const ClipRef& ref = Clip(clip);
  SplitMix64 rng = FrameRng(seed, 0xA06E47ULL, dataset_.Sequence(ref.sequence).id, ref.first_frame);
  ClipAugmentation a;
  if (options_.crop_width_px > 0) {
    RAYFUSION_CHECK(options_.crop_width_px <= width_px && options_.crop_height_px <= height_px,
                    "data.augment.crop_width x crop_height = ", options_.crop_width_px, "x", options_.crop_height_px,
                    " is larger than the ", width_px, "x", height_px, " frames of sequence '",
                    dataset_.Sequence(ref.sequence).id, "'");
    a.crop_width_px = options_.crop_width_px;
    a.crop_height_px = options_.crop_height_px;
    a.crop_x0_px = static_cast<int>(rng.Below(width_px - a.crop_width_px + 1));
    const int y_range = height_px - a.crop_height_px + 1;
    const int y_drawn = static_cast<int>(rng.Below(y_range));  // drawn either way: the same x, flip and jitter
    a.crop_y0_px = options_.crop_bottom ? height_px - a.crop_height_px : y_drawn;
  }
  a.hflip = options_.hflip && rng.Uniform() < 0.5;
  if (options_.color_jitter > 0) {
    const double j = options_.color_jitter;
    a.brightness = rng.Uniform(1 - j, 1 + j);
    a.contrast = rng.Uniform(1 - j, 1 + j);
    a.saturation = rng.Uniform(1 - j, 1 + j);
  }
  return a;
}

std::vector<Frame> ClipDataset::LoadClip(int64_t clip, uint64_t seed) const {
  const ClipRef& ref = Clip(clip);
  std::vector<Frame> frames;
  frames.reserve(options_.length);
  SplitMix64 thinning = FrameRng(seed, 0x7A1EULL, dataset_.Sequence(ref.sequence).id, ref.first_frame);
  // One density share for the whole clip (log-uniform: as many clips at a tenth to a third as at a third to all).
  double density_share = 1.0;
  if (options_.sparse_density_min < 1.0) {
    SplitMix64 density = FrameRng(seed, 0xDE5171ULL, dataset_.Sequence(ref.sequence).id, ref.first_frame);
    const bool thin = density.Uniform() < options_.sparse_density_prob;
    const double u = density.Uniform();
    if (thin) density_share = std::exp(std::log(options_.sparse_density_min) * u);
  }
  for (int64_t t = 0; t < options_.length; ++t) {
    frames.push_back(dataset_.LoadFrame(ref.sequence, ref.first_frame + t));
    sampler_.Apply(frames.back(), seed);
    if (density_share < 1.0) {
      SplitMix64 keep(MixSeed(MixSeed(seed, 0x5EEDDULL), HashString(DescribeFrame(frames.back()))));
      frames.back().sparse_depth_m = KeepShareOfValidPixels(frames.back().sparse_depth_m, density_share, keep);
    }
    if (t > 0 && options_.fused_sparse_drop > 0.0 && thinning.Uniform() < options_.fused_sparse_drop)
      frames.back().sparse_depth_m =
          KeepShareOfValidPixels(frames.back().sparse_depth_m, options_.fused_sparse_keep, thinning);
  }
  const Frame& first = frames.front();
  for (const Frame& f : frames)
    RAYFUSION_CHECK(f.width() == first.width() && f.height() == first.height(), "clip of ", DescribeFrame(first),
                    " mixes frame sizes: ", first.width(), "x", first.height(), " and ", f.width(), "x", f.height(),
                    " (", DescribeFrame(f), ")");
  const ClipAugmentation a = DrawAugmentation(clip, seed, first.width(), first.height());
  for (Frame& f : frames) a.Apply(f);
  return frames;
}

Frame LoadEvalFrame(const SequenceDataset& dataset, int64_t sequence, int64_t frame, const SparseSampler& sampler,
                    uint64_t seed) {
  Frame f = dataset.LoadFrame(sequence, frame);
  sampler.Apply(f, seed);
  return f;
}

}  // namespace rayfusion
