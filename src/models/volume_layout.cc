#include "models/volume_layout.h"

#include "core/error.h"
#include "models/compute_precision.h"

namespace rayfusion {

namespace F = torch::nn::functional;

namespace {
void CheckVolume(const torch::Tensor& v, const char* what) {
  RAYFUSION_CHECK(v.dim() == 5, what, ": expected a B x C x D x h x w volume, got ", v.sizes());
}
}  // namespace

torch::Tensor ToChannelsLast3d(const torch::Tensor& x) {
  CheckVolume(x, "channels-last volume");
  return x.contiguous(at::MemoryFormat::ChannelsLast3d);
}

torch::Tensor PlaneView(const torch::Tensor& volume) {
  const torch::Tensor v = ToChannelsLast3d(volume);
  const int64_t B = v.size(0), C = v.size(1), D = v.size(2), h = v.size(3), w = v.size(4);
  // B x D x C x h x w with strides (D h w C, h w C, 1, w C, C): B and D merge, the rest is NHWC.
  return v.permute({0, 2, 1, 3, 4}).reshape({B * D, C, h, w});
}

torch::Tensor FromPlaneView(const torch::Tensor& planes, int64_t batch) {
  const torch::Tensor p = planes.contiguous(at::MemoryFormat::ChannelsLast);
  const int64_t C = p.size(1), h = p.size(2), w = p.size(3);
  return p.view({batch, p.size(0) / batch, C, h, w}).permute({0, 2, 1, 3, 4});
}

torch::Tensor RayView(const torch::Tensor& volume) {
  const torch::Tensor v = ToChannelsLast3d(volume);
  const int64_t B = v.size(0), C = v.size(1), D = v.size(2), P = v.size(3) * v.size(4);
  // h and w merge (stride of h = w * stride of w): B x C x D x (h w) with NHWC strides. Through the
  // token order and back rather than one reshape: for B = 1 that reshape left the batch a stride of C,
  // and LibTorch's suggest_memory_format() (which checks every stride) then called the view NCHW, so a
  // conv with an ambiguous 1x1 weight copied it to NCHW and ran there (12 ms per 384 x 512 frame).
  return v.permute({0, 2, 3, 4, 1}).reshape({B, D, P, C}).permute({0, 3, 1, 2});
}

torch::Tensor FromRayView(const torch::Tensor& rays, int64_t h, int64_t w) {
  const torch::Tensor r = rays.contiguous(at::MemoryFormat::ChannelsLast);
  return r.view({r.size(0), r.size(1), r.size(2), h, w});
}

torch::Tensor TokenView(const torch::Tensor& volume) {
  const torch::Tensor v = ToChannelsLast3d(volume);
  return v.permute({0, 2, 3, 4, 1}).reshape({v.size(0), v.size(2), v.size(3) * v.size(4), v.size(1)});
}

torch::Tensor FromTokenView(const torch::Tensor& tokens, int64_t h, int64_t w) {
  RAYFUSION_CHECK(tokens.dim() == 4 && tokens.size(2) == h * w, "tokens: expected B x D x (", h, " x ", w,
                  ") x C, got ", tokens.sizes());
  const torch::Tensor t = tokens.contiguous();
  return t.view({t.size(0), t.size(1), h, w, t.size(3)}).permute({0, 4, 1, 2, 3});
}

torch::Tensor UpsampleNearestVolume(const torch::Tensor& volume, const std::vector<int64_t>& size_dhw) {
  RAYFUSION_CHECK(size_dhw.size() == 3, "volume upsampling: need D, h, w, got ", size_dhw.size(), " sizes");
  const int64_t B = volume.size(0), D = volume.size(2);
  // Nearest is separable: the same source index per axis as 3D nearest, (h, w) per plane, then D per pixel.
  const torch::Tensor planes = F::interpolate(
      PlaneView(volume),
      F::InterpolateFuncOptions().size(std::vector<int64_t>{size_dhw[1], size_dhw[2]}).mode(torch::kNearest));
  const torch::Tensor spatial = FromPlaneView(planes, B);
  if (size_dhw[0] == D) return spatial;
  const torch::Tensor rays = F::interpolate(
      RayView(spatial), F::InterpolateFuncOptions()
                            .size(std::vector<int64_t>{size_dhw[0], size_dhw[1] * size_dhw[2]})
                            .mode(torch::kNearest));
  return FromRayView(rays, size_dhw[1], size_dhw[2]);
}

torch::Tensor CatChannels(const std::vector<torch::Tensor>& parts) {
  RAYFUSION_CHECK(!parts.empty(), "CatChannels: nothing to concatenate");
  std::vector<torch::Tensor> last;  // B x D x h x w x C_i views
  for (const torch::Tensor& p : parts) {
    CheckVolume(p, "CatChannels");
    last.push_back(p.permute({0, 2, 3, 4, 1}));
  }
  return torch::cat(last, -1).permute({0, 4, 1, 2, 3});
}

torch::Tensor PointwiseConv3d(const torch::Tensor& volume, const torch::Tensor& weight, const torch::Tensor& bias) {
  CheckVolume(volume, "pointwise conv");
  RAYFUSION_CHECK(weight.dim() == 5 && weight.size(1) == volume.size(1) && weight.size(2) == 1 && weight.size(3) == 1 &&
                      weight.size(4) == 1,
                  "pointwise conv: weight ", weight.sizes(), " is not 1x1x1 over ", volume.size(1), " channels");
  // A 1x1 conv2d on the channels-last ray view: oneDNN runs it ~4x faster than the equivalent matmul.
  const torch::Tensor out =
      PrecisionConv2d(RayView(volume), weight.flatten(2).unsqueeze(3).contiguous(at::MemoryFormat::ChannelsLast),
                      F::Conv2dFuncOptions().bias(bias));
  return FromRayView(out, volume.size(3), volume.size(4));
}

torch::Tensor TokenLinear(const torch::Tensor& tokens, const torch::nn::Linear& linear, bool elu) {
  RAYFUSION_CHECK(tokens.dim() == 4 && tokens.size(3) == linear->weight.size(1), "token linear: expected B x D x P x ",
                  linear->weight.size(1), " tokens, got ", tokens.sizes());
  const torch::Tensor image = tokens.contiguous().permute({0, 3, 1, 2});  // B x C x D x P, NHWC strides
  const torch::Tensor weight = linear->weight.view({linear->weight.size(0), linear->weight.size(1), 1, 1});
  // The ELU inside the conv at inference, else in place on the conv's own output, not on the token view
  // below: autograd copies a view's whole base back for an in-place op on it (CopySlices).
  const torch::Tensor out = PrecisionConv2dActivation(image, weight, F::Conv2dFuncOptions().bias(linear->bias),
                                                      elu ? ConvActivation::kElu : ConvActivation::kNone);
  return out.permute({0, 2, 3, 1}).contiguous();
}

}  // namespace rayfusion
