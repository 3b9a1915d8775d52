#include "data/batch.h"

#include "core/error.h"
#include "data/sparse_sampler.h"

namespace rayfusion {

namespace {

// A CV_32F H x W map as a 1 x H x W tensor (copied: the Mat may die before the tensor).
torch::Tensor MapToTensor(const cv::Mat& map) {
  cv::Mat contiguous = map.isContinuous() ? map : map.clone();
  return torch::from_blob(contiguous.data, {1, contiguous.rows, contiguous.cols}, torch::kFloat32).clone();
}

void CheckMap(const Frame& frame, const cv::Mat& map, const char* what) {
  RAYFUSION_CHECK(map.type() == CV_32F, DescribeFrame(frame), ": ", what, " must be CV_32F metres");
  RAYFUSION_CHECK(map.rows == frame.height() && map.cols == frame.width(), DescribeFrame(frame), ": ", what, " is ",
                  map.cols, "x", map.rows, " but the RGB image is ", frame.width(), "x", frame.height());
}

}  // namespace

FrameBatch MakeFrameBatch(const std::vector<Frame>& frames) {
  RAYFUSION_CHECK(!frames.empty(), "MakeFrameBatch: no frames");
  const Frame& first = frames.front();
  bool any_gt = false;
  for (const Frame& f : frames) {
    RAYFUSION_CHECK(!f.rgb.empty() && f.rgb.type() == CV_8UC3, DescribeFrame(f), ": RGB must be a CV_8UC3 image");
    RAYFUSION_CHECK(f.height() == first.height() && f.width() == first.width(), "cannot batch frames of different sizes: ",
                    DescribeFrame(first), " is ", first.width(), "x", first.height(), " but ", DescribeFrame(f), " is ",
                    f.width(), "x", f.height());
    CheckMap(f, f.sparse_depth_m, "sparse depth");
    if (!f.gt_depth_m.empty()) {
      CheckMap(f, f.gt_depth_m, "ground truth");
      any_gt = true;
    }
  }
  const int64_t B = static_cast<int64_t>(frames.size()), H = first.height(), W = first.width();
  FrameBatch batch;
  batch.rgb = torch::empty({B, 3, H, W}, torch::kFloat32);
  batch.sparse_depth_m = torch::empty({B, 1, H, W}, torch::kFloat32);
  if (any_gt) batch.gt_depth_m = torch::zeros({B, 1, H, W}, torch::kFloat32);
  batch.K = torch::empty({B, 3, 3}, torch::kFloat32);
  batch.cam_to_world = torch::empty({B, 4, 4}, torch::kFloat32);
  batch.pose_valid = torch::empty({B}, torch::kBool);
  for (int64_t b = 0; b < B; ++b) {
    const Frame& f = frames[b];
    cv::Mat rgb = f.rgb.isContinuous() ? f.rgb : f.rgb.clone();
    torch::Tensor hwc = torch::from_blob(rgb.data, {H, W, 3}, torch::kUInt8);
    batch.rgb[b] = hwc.permute({2, 0, 1}).to(torch::kFloat32).div_(255.0f);
    batch.sparse_depth_m[b] = MapToTensor(f.sparse_depth_m);
    if (!f.gt_depth_m.empty()) batch.gt_depth_m[b] = MapToTensor(f.gt_depth_m);
    batch.K[b] = f.K.ToTensor();
    batch.cam_to_world[b] = f.cam_to_world.ToTensor();
    batch.pose_valid[b] = f.has_pose;
    batch.sequence_ids.push_back(f.sequence_id);
    batch.frame_ids.push_back(f.frame_id);
    batch.frame_indices.push_back(f.index);
  }
  return batch;
}

ClipBatch MakeClipBatch(const std::vector<std::vector<Frame>>& clips) {
  RAYFUSION_CHECK(!clips.empty(), "MakeClipBatch: no clips");
  const size_t T = clips.front().size();
  RAYFUSION_CHECK(T > 0, "MakeClipBatch: empty clip");
  for (const auto& clip : clips)
    RAYFUSION_CHECK(clip.size() == T, "cannot batch clips of different lengths: ", T, " and ", clip.size(),
                    " frames (the clip starting at ", clip.empty() ? std::string("?") : DescribeFrame(clip.front()), ")");
  ClipBatch batch;
  batch.reserve(T);
  std::vector<Frame> step(clips.size());
  for (size_t t = 0; t < T; ++t) {
    for (size_t b = 0; b < clips.size(); ++b) step[b] = clips[b][t];
    batch.push_back(MakeFrameBatch(step));
  }
  return batch;
}

FrameBatch ToDevice(const FrameBatch& batch, const torch::Device& device) {
  FrameBatch out = batch;
  out.rgb = batch.rgb.to(device);
  out.sparse_depth_m = batch.sparse_depth_m.to(device);
  if (batch.gt_depth_m.defined()) out.gt_depth_m = batch.gt_depth_m.to(device);
  out.K = batch.K.to(device);
  out.cam_to_world = batch.cam_to_world.to(device);
  out.pose_valid = batch.pose_valid.to(device);
  return out;
}

}  // namespace rayfusion
