#include "models/sample_accumulation.h"

#include "core/error.h"
#include "core/option_binder.h"
#include "models/volume_alignment.h"

namespace rayfusion {

using torch::indexing::Slice;

void SampleAccumulationOptions::Bind(OptionBinder& b) {
  b.Int("model.sample_accumulation.max_age_frames", &max_age_frames,
        "frames the fused path carries a frame's sparse samples, reprojected with the poses into each later frame's "
        "sparse input (0 = off: each frame's own samples only, the paper's input)",
        0, 1000);
}

torch::Tensor OwnSamples(const torch::Tensor& sparse_depth_m) {
  return torch::cat({sparse_depth_m, torch::zeros_like(sparse_depth_m)}, 1);
}

torch::Tensor ReprojectSamples(const torch::Tensor& samples, const torch::Tensor& previous_cam_to_world,
                               const torch::Tensor& current_cam_to_world, const torch::Tensor& K,
                               int64_t max_age_frames, double depth_min_m, double depth_max_m) {
  RAYFUSION_CHECK(samples.dim() == 4 && samples.size(1) == 2, "carried samples must be B x 2 x H x W, got ",
                  samples.sizes());
  const int64_t B = samples.size(0), H = samples.size(2), W = samples.size(3), HW = H * W;
  // Poses and intrinsics in float32, whatever the step computes in (bf16 inference keeps them float32).
  const auto f32 = samples.options().dtype(torch::kFloat32);
  const torch::Tensor s = samples.to(torch::kFloat32);
  const torch::Tensor depth = s.index({Slice(), 0}).reshape({B, HW});
  const torch::Tensor age = s.index({Slice(), 1}).reshape({B, HW}) + 1.0;
  const torch::Tensor Kf = K.to(f32);
  auto k = [&](int64_t r, int64_t c) { return Kf.index({Slice(), r, c}).view({B, 1}); };
  const torch::Tensor fx = k(0, 0), fy = k(1, 1), cx = k(0, 2), cy = k(1, 2);
  const torch::Tensor v = torch::arange(H, f32).view({H, 1}).expand({H, W}).reshape({1, HW});
  const torch::Tensor u = torch::arange(W, f32).view({1, W}).expand({H, W}).reshape({1, HW});
  // X in the previous camera, then in the current one: X' = T_t^-1 T_{t-1} X.
  const torch::Tensor points = torch::stack({(u - cx) / fx * depth, (v - cy) / fy * depth, depth}, 1);  // B x 3 x HW
  const torch::Tensor T = torch::matmul(RigidInverse(current_cam_to_world.to(f32)), previous_cam_to_world.to(f32));
  const torch::Tensor moved = torch::matmul(T.index({Slice(), Slice(0, 3), Slice(0, 3)}), points) +
                              T.index({Slice(), Slice(0, 3), Slice(3, 4)});
  const torch::Tensor z = moved.index({Slice(), 2});
  const torch::Tensor z_safe = torch::where(z > 0, z, torch::ones_like(z));
  const torch::Tensor ur = (moved.index({Slice(), 0}) / z_safe * fx + cx).round();
  const torch::Tensor vr = (moved.index({Slice(), 1}) / z_safe * fy + cy).round();
  const torch::Tensor keep = (depth > 0) & (age <= static_cast<double>(max_age_frames)) & (z > depth_min_m) &
                             (z <= depth_max_m) & (ur >= 0) & (ur <= W - 1) & (vr >= 0) & (vr <= H - 1);
  // A flat index per sample into B x H x W; every dropped sample gets B * HW, past the last pixel.
  const torch::Tensor batch = torch::arange(B, f32.dtype(torch::kLong)).view({B, 1}) * HW;
  const torch::Tensor spare = torch::full({B, HW}, B * HW, f32.dtype(torch::kLong));
  const torch::Tensor index = torch::where(keep, batch + vr.clamp(0, H - 1).to(torch::kLong) * W +
                                                     ur.clamp(0, W - 1).to(torch::kLong),
                                           spare)
                                  .reshape({B * HW});
  // z-buffer: the nearest sample wins a pixel. One sort by (pixel, depth), packed into one float64 key
  // (pixel * scale + depth, depth < scale: exact to far below a millimetre), then the first of each pixel's
  // run; unlike scatter_reduce (beta in LibTorch 1.13, with a warning) it writes each pixel once.
  const torch::Tensor z_flat = torch::where(keep, z, torch::zeros_like(z)).reshape({B * HW});
  const double scale = 2.0 * depth_max_m + 1.0;
  const torch::Tensor order = torch::argsort(index.to(torch::kFloat64) * scale + z_flat.to(torch::kFloat64));
  const torch::Tensor sorted = index.index({order});
  const torch::Tensor first = torch::cat({torch::ones({1}, sorted.options().dtype(torch::kBool)),
                                          sorted.narrow(0, 1, B * HW - 1) != sorted.narrow(0, 0, B * HW - 1)});
  const torch::Tensor wins = first & (sorted < B * HW);
  const torch::Tensor won = order.index({wins}), pixel = sorted.index({wins});
  const torch::Tensor out_depth = torch::zeros({B * HW}, f32).index_put_({pixel}, z_flat.index({won}));
  const torch::Tensor out_age = torch::zeros({B * HW}, f32).index_put_({pixel}, age.reshape({B * HW}).index({won}));
  return torch::stack({out_depth.view({B, H, W}), out_age.view({B, H, W})}, 1).to(samples.scalar_type());
}

torch::Tensor MergeSamples(const torch::Tensor& sparse_depth_m, const torch::Tensor& reprojected) {
  RAYFUSION_CHECK(reprojected.dim() == 4 && reprojected.size(1) == 2 &&
                      reprojected.size(0) == sparse_depth_m.size(0) &&
                      reprojected.size(2) == sparse_depth_m.size(2) && reprojected.size(3) == sparse_depth_m.size(3),
                  "carried samples ", reprojected.sizes(), " do not match this frame's sparse map ",
                  sparse_depth_m.sizes(), " (same batch and image size needed)");
  const torch::Tensor rep = reprojected.to(sparse_depth_m.scalar_type());
  const torch::Tensor own = sparse_depth_m > 0;
  return torch::cat({torch::where(own, sparse_depth_m, rep.index({Slice(), Slice(0, 1)})),
                     torch::where(own, torch::zeros_like(sparse_depth_m), rep.index({Slice(), Slice(1, 2)}))},
                    1);
}

torch::Tensor CarrySamples(const torch::Tensor& previous, const torch::Tensor& previous_cam_to_world,
                           const torch::Tensor& previous_valid, const torch::Tensor& sparse_depth_m,
                           const torch::Tensor& cam_to_world, const torch::Tensor& K,
                           const SampleAccumulationOptions& options, double depth_min_m, double depth_max_m) {
  if (!previous.defined()) return OwnSamples(sparse_depth_m);
  torch::Tensor reprojected = ReprojectSamples(previous, previous_cam_to_world, cam_to_world, K, options.max_age_frames,
                                               depth_min_m, depth_max_m);
  if (previous_valid.defined()) reprojected = reprojected * previous_valid.to(reprojected.options()).view({-1, 1, 1, 1});
  return MergeSamples(sparse_depth_m, reprojected);
}

}  // namespace rayfusion
