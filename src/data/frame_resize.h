// data.resize: frames scaled at load, for every reader alike. BuildDataset wraps the reader in a
// ResizedDataset when data.resize is on, so training, evaluation, inference and `rayfusion data` all see
// the same resized frames and K, and no reader needs its own resize code.
//
// Each map is resampled the way its content allows (pixel-centre convention of geometry/intrinsics.h:
// output pixel u has its centre at source coordinate (u + 0.5) / s - 0.5, s = out / in per axis):
//   rgb     cv::INTER_AREA when shrinking (no aliasing), cv::INTER_LINEAR when enlarging.
//   gt      nearest VALID source value, never an average (averaging across a depth edge or a hole would
//           invent depths that are on no surface): an output pixel takes, among the source pixels of its
//           footprint (shrinking: the block of source pixels whose centres map into it; enlarging: the
//           nearest source pixel), the valid one nearest to its centre; 0 when none is valid.
//   sparse  no sample is lost when shrinking: each sample goes to the output pixel containing its centre
//           (enlarging: the output pixel nearest to it, so nothing is duplicated); where several land in
//           one output pixel, the one nearest to that pixel's centre is kept.
//   K       Intrinsics::Resized(from, to).
#pragma once

#include <opencv2/core.hpp>

#include <memory>
#include <mutex>
#include <set>
#include <string>
#include <tuple>
#include <vector>

#include "data/frame.h"
#include "data/sequence_dataset.h"

namespace rayfusion {

class Config;
class OptionBinder;

// data.resize.*: either a factor or a target size (not both).
struct ResizeOptions {
  double factor = 1.0;  // data.resize.factor: output = round(W * factor) x round(H * factor); 1 = off
  int width_px = 0;     // data.resize.width / height: fixed output size in pixels; 0 = off
  int height_px = 0;

  bool enabled() const { return factor != 1.0 || width_px > 0; }
  // The output size for a frame of `input` size (a factor gives a size per frame, so readers whose
  // frames differ in size still work). Throws naming the key when the result is empty.
  cv::Size OutputSize(cv::Size input) const;
  // "data.resize.factor=0.5" or "data.resize.width=320, data.resize.height=240".
  std::string Describe() const;

  // data.resize.* (core/option_binder.h); only one of height / width set, or a factor != 1 together with a
  // target size, is an error naming the keys.
  void Bind(OptionBinder& b);
};

// Resizes every map of `frame` to out_w x out_h pixels (see the top of this file) and updates K. Types
// are kept (rgb CV_8UC3, depths CV_32F metres); an empty gt (or sparse) map stays empty. A frame already
// of that size is left as it is. Throws naming the frame when its maps differ in size or type.
void ResizeFrame(Frame& frame, int out_w, int out_h);

// The two depth resamplings on their own (CV_32F, 0 = invalid / no sample), for tests and reuse.
cv::Mat ResizeDenseDepth(const cv::Mat& depth_m, cv::Size out);
cv::Mat ResizeSparseDepth(const cv::Mat& depth_m, cv::Size out);

// A reader whose frames are resized at load. Forwards everything else to the wrapped reader.
class ResizedDataset : public SequenceDataset {
 public:
  ResizedDataset(std::unique_ptr<SequenceDataset> inner, const ResizeOptions& options);

  std::string Name() const override { return inner_->Name(); }
  int64_t NumSequences() const override { return inner_->NumSequences(); }
  const SequenceInfo& Sequence(int64_t sequence) const override { return inner_->Sequence(sequence); }
  Frame LoadFrame(int64_t sequence, int64_t frame) const override;
  // The reader's notes plus one saying how frames are resized ("frames resized from 540x360 to 270x180
  // (data.resize.factor=0.5)", one size pair per distinct frame size read so far).
  std::vector<std::string> Notes() const override;

 private:
  std::unique_ptr<SequenceDataset> inner_;
  ResizeOptions options_;
  // (in_w, in_h, out_w, out_h) of the frames read so far, for the note. Loader threads call LoadFrame
  // concurrently, hence the mutex.
  mutable std::mutex sizes_mutex_;
  mutable std::set<std::tuple<int, int, int, int>> sizes_seen_;
};

}  // namespace rayfusion
