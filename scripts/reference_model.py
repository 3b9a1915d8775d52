#!/usr/bin/python3
"""Eager PyTorch reference of the RayFusion network, for the speed comparison of the benchmark.

The same network as the C++ model in src/models/ (same layers, shapes, defaults of its options structs,
`rayfusion info --all-keys`, and exactly the same parameter count per variant), written the plain way a
Python researcher would: nn.Conv3d (1,3,3)/(3,1,1) + nn.BatchNorm3d + ELU on NCDHW tensors, max_pool3d /
interpolate / cat for the U-Net, grid_sample for alignment and the NLSPN taps, per-ray attention with
matmul + softmax on (B, rays, heads, D, dh) (RayAttentionImpl's torch-op branch, not the C++ CPU kernels),
none of the channels-last views or fused kernels of the C++ code. Weights are random (seeded): this
measures speed and memory, not accuracy.

Mirrors: Pseudo3dConv - pseudo3d_conv.cc; UNet3d - unet3d.cc; BasicBlock2d, RgbdEncoder - rgbd_encoder.cc;
sparse_volume_quarter, CostVolumeBuilder - cost_volume_builder.cc; align_volume - volume_alignment.cc;
plane_encoding, RayAttention - ray_attention.cc; RayFusion - ray_fusion_stage.cc; DepthRegression -
depth_regression.cc; NLSPN - nlspn.cc; RayFusionModel - rayfusion_model.cc and model_registry.cc;
main() - RunModelBenchmark in model_benchmark.cc.

  /usr/bin/python3 scripts/reference_model.py [--variant rayfusion] [--height 384] [--width 512]
      [--frames 3] [--warmup 1] [--threads 2] [--json] [--train-step [--clip 3] [--batch 1]]
"""
import argparse
import json
import math
import resource
import statistics
import time

import torch
import torch.nn as nn
import torch.nn.functional as F

D_MIN, D_MAX, PLANES = 0.001, 10.0, 16  # model.depth_min_m, model.depth_max_m, model.num_planes
STEP = (D_MAX - D_MIN) / (PLANES - 1)
# The C++ defaults model.fusion.gated and model.fusion.previous_residual.
GATED, PREVIOUS_RESIDUAL = True, True
# Variant -> (fusion, use_spn, parameters of the C++ model).
VARIANTS = {"rayfusion": (True, True, 1147353), "rayfusion_no_spn": (True, False, 1108848),
            "rayfusion_no_fusion": (False, False, 1036880)}


class Pseudo3dConv(nn.Sequential):
    def __init__(self, cin, cout):
        super().__init__(nn.Conv3d(cin, cout, (1, 3, 3), padding=(0, 1, 1), bias=False), nn.BatchNorm3d(cout),
                         nn.ELU(inplace=True),
                         nn.Conv3d(cout, cout, (3, 1, 1), padding=(1, 0, 0), bias=False), nn.BatchNorm3d(cout),
                         nn.ELU(inplace=True))


class UNet3d(nn.Module):
    def __init__(self, cin, fmaps=(32, 48, 72, 96), cout=32):
        super().__init__()
        ins = [cin] + list(fmaps[:-1])
        self.encoders = nn.ModuleList(nn.Sequential(Pseudo3dConv(i, f), Pseudo3dConv(f, f)) for i, f in zip(ins, fmaps))
        self.decoders = nn.ModuleList(nn.Sequential(Pseudo3dConv(fmaps[l] + fmaps[l + 1], fmaps[l]),
                                                    Pseudo3dConv(fmaps[l], fmaps[l]))
                                      for l in range(len(fmaps) - 2, -1, -1))
        self.final_conv = nn.Conv3d(fmaps[0], cout, 1)

    def forward(self, x):
        skips = []
        for l, enc in enumerate(self.encoders):
            if l > 0:
                x = F.max_pool3d(x, 2, ceil_mode=True)
            x = enc(x)
            skips.append(x)
        for j, dec in enumerate(self.decoders):
            skip = skips[-2 - j]
            x = dec(torch.cat([skip, F.interpolate(x, size=skip.shape[2:], mode="nearest")], 1))
        return self.final_conv(x)


class BasicBlock2d(nn.Module):
    def __init__(self, cin, cout, stride):
        super().__init__()
        self.conv1, self.bn1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False), nn.BatchNorm2d(cout)
        self.conv2, self.bn2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False), nn.BatchNorm2d(cout)
        self.downsample = (nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout))
                           if stride != 1 or cin != cout else nn.Identity())

    def forward(self, x):
        y = F.relu(self.bn1(self.conv1(x)))
        return F.relu(self.bn2(self.conv2(y)) + self.downsample(x))


class RgbdEncoder(nn.Module):
    def __init__(self, cin=4, ch=(32, 64, 128), feat=16):
        super().__init__()
        self.conv1, self.bn1 = nn.Conv2d(cin, ch[0], 3, 1, 1, bias=False), nn.BatchNorm2d(ch[0])
        self.layer1, self.layer2, self.layer3 = BasicBlock2d(ch[0], ch[0], 1), BasicBlock2d(ch[0], ch[1], 2), \
            BasicBlock2d(ch[1], ch[2], 2)
        self.head1, self.head2, self.head3 = nn.Conv2d(ch[0], feat, 1), nn.Conv2d(ch[1], feat, 1), nn.Conv2d(ch[2], feat, 1)

    def forward(self, x):
        f1 = self.layer1(F.relu(self.bn1(self.conv1(x))))
        f2 = self.layer2(f1)
        f4 = self.layer3(f2)
        return torch.cat([self.head1(F.avg_pool2d(f1, 4)), self.head2(F.avg_pool2d(f2, 2)), self.head3(f4)], 1)


def sparse_volume_quarter(sparse):
    """Occupancy and residual on the planes, per-plane pixel-unshuffle to 1/4: B x 32 x D x h x w."""
    B, _, H, W = sparse.shape
    coord = (sparse - D_MIN) / STEP
    index = coord.round().clamp(0, PLANES - 1)
    planes = torch.arange(PLANES, dtype=sparse.dtype).view(1, PLANES, 1, 1)
    occupancy = ((planes == index) & (sparse > 0)).to(sparse.dtype)
    residual = occupancy * (coord - index).clamp(-0.5, 0.5)
    per_plane = lambda v: F.pixel_unshuffle(v, 4).view(B, PLANES, 16, H // 4, W // 4).permute(0, 2, 1, 3, 4)
    return torch.cat([per_plane(occupancy), per_plane(residual)], 1)


class CostVolumeBuilder(nn.Module):
    def __init__(self):
        super().__init__()
        self.encoder = RgbdEncoder(4, (32, 64, 128), 16)
        self.unet = UNet3d(32 + 3 * 16, (32, 48, 72, 96), 32)

    def forward(self, rgb, sparse):
        feats = self.encoder(torch.cat([rgb, sparse], 1))  # sparse depth in metres (model.cost_volume.encoder_depth_input)
        image_volume = feats.unsqueeze(2).expand(-1, -1, PLANES, -1, -1)
        return self.unet(torch.cat([sparse_volume_quarter(sparse), image_volume], 1))


def quarter_intrinsics(K):
    Kq = K.clone()
    Kq[:, 0, 0] *= 0.25
    Kq[:, 1, 1] *= 0.25
    Kq[:, :2, 2] = (Kq[:, :2, 2] + 0.5) * 0.25 - 0.5
    return Kq


def align_volume(prev, prev_pose, cur_pose, Kq):
    """Inverse-warps the previous fused volume into the current camera (trilinear, zeros outside)."""
    B, _, D, h, w = prev.shape
    rel = torch.linalg.inv(prev_pose) @ cur_pose
    R, t = rel[:, :3, :3], rel[:, :3, 3:]
    v, u = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij")
    fx, fy, cx, cy = (Kq[:, i, j].view(B, 1) for i, j in ((0, 0), (1, 1), (0, 2), (1, 2)))
    rays = torch.stack([(u.reshape(1, -1) - cx) / fx, (v.reshape(1, -1) - cy) / fy, torch.ones(B, h * w)], 1)
    depths = (D_MIN + STEP * torch.arange(D, dtype=torch.float32)).view(1, 1, D, 1)
    X = (R @ rays).unsqueeze(2) * depths + t.unsqueeze(3)  # B x 3 x D x hw
    x, y, z = X[:, 0], X[:, 1], X[:, 2]
    front = z > 1e-6
    z_safe = torch.where(front, z, torch.ones_like(z))
    up, vp, ip = fx.unsqueeze(1) * x / z_safe + cx.unsqueeze(1), fy.unsqueeze(1) * y / z_safe + cy.unsqueeze(1), \
        (z - D_MIN) / STEP
    inside = lambda c, n: (c >= -1e-3) & (c <= n - 1 + 1e-3)
    valid = front & inside(up, w) & inside(vp, h) & inside(ip, D)
    norm = lambda c, n: c * (2.0 / max(n - 1, 1)) - 1.0
    far = torch.full_like(z, -3.0)
    grid = torch.stack([torch.where(valid, norm(up, w), far), torch.where(valid, norm(vp, h), far),
                        torch.where(valid, norm(ip, D), far)], -1).view(B, D, h, w, 3)
    mask = valid.view(B, 1, D, h, w).float()
    return F.grid_sample(prev, grid, mode="bilinear", padding_mode="zeros", align_corners=True) * mask, mask


def plane_encoding(D, C):
    angle = torch.arange(D, dtype=torch.float32).unsqueeze(1) * torch.exp(
        torch.arange(0, C, 2, dtype=torch.float32) * (-math.log(10000.0) / C))
    pe = torch.zeros(D, C)
    pe[:, 0::2], pe[:, 1::2] = torch.sin(angle), torch.cos(angle)[:, :C // 2]
    return pe


class RayAttention(nn.Module):
    def __init__(self, C=32, heads=4):
        super().__init__()
        self.heads = heads
        self.q_proj, self.k_proj, self.v_proj, self.out_proj = (nn.Linear(C, C) for _ in range(4))

    def forward(self, query, key, value, key_mask=None):  # B x L x P x C tokens; key_mask B x Dk x P bool
        B, Dq, P, C = query.shape
        Dk, dh = key.shape[1], C // self.heads
        split = lambda x, L: x.view(B, L, P, self.heads, dh).permute(0, 2, 3, 1, 4)  # B P heads L dh
        q, k, v = split(self.q_proj(query), Dq), split(self.k_proj(key), Dk), split(self.v_proj(value), Dk)
        scores = torch.matmul(q, k.transpose(-2, -1)) / math.sqrt(dh)
        if key_mask is not None:
            scores = scores.masked_fill(~key_mask.permute(0, 2, 1).view(B, P, 1, 1, Dk), -1e9)
        out = torch.matmul(torch.softmax(scores, -1), v).permute(0, 3, 1, 2, 4).reshape(B, Dq, P, C)
        return self.out_proj(out)


class RayFusion(nn.Module):
    def __init__(self, C=32, heads=4, ffn=128, conv_layers=2, gated=GATED, previous_residual=PREVIOUS_RESIDUAL):
        super().__init__()
        self.current_context = nn.Sequential(*(Pseudo3dConv(C, C) for _ in range(conv_layers)))
        self.previous_context = nn.Sequential(*(Pseudo3dConv(C, C) for _ in range(conv_layers)))
        self.self_attention, self.previous_self_attention, self.cross_attention = (RayAttention(C, heads) for _ in range(3))
        self.norm_self, self.norm_previous, self.norm_ffn = (nn.LayerNorm(C) for _ in range(3))
        # model.fusion.gated: CA = SA_t + g * update, g per channel from 0; else CA = LN(SA_t + update).
        self.cross_gate = nn.Parameter(torch.zeros(C)) if gated else None
        self.norm_cross = None if gated else nn.LayerNorm(C)
        # model.fusion.previous_residual: update += W SA_{t-1} on valid voxels (same plane).
        self.previous_skip = nn.Linear(C, C) if previous_residual else None
        self.ffn1, self.ffn2 = nn.Linear(C, ffn), nn.Linear(ffn, C)

    def forward(self, current, aligned=None, mask=None):
        B, C, D, h, w = current.shape
        tokens = lambda vol: vol.permute(0, 2, 3, 4, 1).reshape(B, D, h * w, C)
        pe = plane_encoding(D, C).view(1, D, 1, C)
        cur = tokens(self.current_context(current)) + pe
        fused = self.norm_self(cur + self.self_attention(cur, cur, cur))
        if aligned is not None:
            prev = tokens(self.previous_context(aligned)) + pe
            sa_prev = self.norm_previous(prev + self.previous_self_attention(prev, prev, prev))
            key_mask = mask.reshape(B, D, h * w) > 0.5
            has_prev = key_mask.any(1, keepdim=True)  # rays without a valid key keep SA_t
            update = self.cross_attention(fused, sa_prev, sa_prev, key_mask | ~has_prev)
            if self.previous_skip is not None:
                update = update + self.previous_skip(sa_prev) * key_mask.unsqueeze(3)
            ca = fused + update * self.cross_gate if self.cross_gate is not None else self.norm_cross(fused + update)
            fused = torch.where(has_prev.unsqueeze(3), ca, fused)
        fused = self.norm_ffn(fused + self.ffn2(F.elu(self.ffn1(fused))))
        return fused.view(B, D, h, w, C).permute(0, 4, 1, 2, 3)


class DepthRegression(nn.Module):
    def __init__(self, C=32):
        super().__init__()
        self.conv = nn.Conv3d(C, 16, 3, padding=1, bias=False)

    def forward(self, volume):
        B, _, D, h, w = volume.shape
        logits = F.pixel_shuffle(self.conv(volume).transpose(1, 2).reshape(B, D * 16, h, w), 4)
        prob = torch.softmax(logits, 1)
        depths = D_MIN + STEP * torch.arange(D, dtype=torch.float32)
        return (prob * depths.view(1, -1, 1, 1)).sum(1, keepdim=True), prob


class NLSPN(nn.Module):
    def __init__(self, c=52, iterations=18, gamma=0.5):
        super().__init__()
        self.iterations = iterations
        self.conv1, self.conv2, self.conv_out = nn.Conv2d(6, c, 3, padding=1), nn.Conv2d(c, c, 3, padding=1), \
            nn.Conv2d(c, 24, 3, padding=1)
        nn.init.zeros_(self.conv_out.weight)
        nn.init.zeros_(self.conv_out.bias)
        self.gamma = nn.Parameter(torch.full((1,), gamma))

    def forward(self, depth, confidence, rgb, sparse):
        B, _, H, W = depth.shape
        scale = depth.mean((1, 2, 3), keepdim=True).clamp_min(1e-6)
        out = self.conv_out(F.relu(self.conv2(F.relu(self.conv1(
            torch.cat([rgb, depth / scale, confidence, sparse / scale], 1))))))
        offsets, raw_affinity = out[:, :16].view(B, 8, 2, H, W), out[:, 16:]
        dy = torch.tensor([-1., -1, -1, 0, 0, 1, 1, 1]).view(1, 8, 1, 1)
        dx = torch.tensor([-1., 0, 1, -1, 1, -1, 0, 1]).view(1, 8, 1, 1)
        pos_y = torch.arange(H, dtype=torch.float32).view(1, 1, H, 1) + dy + offsets[:, :, 0]
        pos_x = torch.arange(W, dtype=torch.float32).view(1, 1, 1, W) + dx + offsets[:, :, 1]
        grid = torch.stack([pos_x * (2.0 / max(W - 1, 1)) - 1, pos_y * (2.0 / max(H - 1, 1)) - 1], -1).view(B, 8 * H, W, 2)
        taps = lambda img, pad: F.grid_sample(img, grid, "bilinear", pad, align_corners=True).view(B, 8, H, W)
        affinity = torch.tanh(raw_affinity) / (self.gamma * 8.0 + 1e-8) * taps(confidence, "zeros")
        affinity = affinity / affinity.abs().sum(1, keepdim=True).clamp_min(1.0)
        centre = 1.0 - affinity.sum(1, keepdim=True)
        fixed = sparse > 0
        for _ in range(self.iterations):
            depth = centre * depth + (affinity * taps(depth, "border")).sum(1, keepdim=True)
            depth = torch.where(fixed, sparse, depth)
        return depth


class RayFusionModel(nn.Module):
    def __init__(self, use_fusion=True, use_spn=True):
        super().__init__()
        self.cost_volume = CostVolumeBuilder()
        self.fusion = RayFusion() if use_fusion else None
        self.regression = DepthRegression()
        self.refinement = NLSPN() if use_spn else None

    def step(self, rgb, sparse, K, pose, state=None):
        """One online frame; state = (fused volume, cam_to_world) of the previous frame or None."""
        volume = self.cost_volume(rgb, sparse)
        fused = volume
        if self.fusion is not None:
            aligned = align_volume(state[0], state[1], pose, quarter_intrinsics(K)) if state else (None, None)
            fused = self.fusion(volume, *aligned)
        coarse, prob = self.regression(fused)
        depth = coarse
        if self.refinement is not None:
            depth = self.refinement(coarse, prob.max(1, keepdim=True)[0], rgb, sparse)  # model.spn.confidence max_prob
        self.last_coarse, self.last_prob = coarse, prob  # for the training loss
        return depth, (fused, pose)


def masked_mean(per_pixel, mask):
    return (per_pixel * mask).sum() / mask.sum().clamp_min(1.0)


def rayfusion_loss(coarse, refined, prob, gt, has_refinement):
    """RayFusionLoss of src/train/losses.cc with the default weights (1, 1, 1): L1 on D_t, soft-label CE on
    P_t (linear interpolation between the two nearest planes), L1 on D'_t; masked to gt > 0."""
    valid = (gt > 0).float()
    coord = ((gt.clamp(D_MIN, D_MAX) - D_MIN) / STEP).clamp(0, PLANES - 1)
    lower = coord.floor().clamp_max(PLANES - 1)
    upper = (lower + 1).clamp_max(PLANES - 1)
    w_upper = torch.where(upper > lower, coord - lower, torch.zeros_like(coord))
    labels = torch.zeros(gt.shape[0], PLANES, *gt.shape[2:])
    labels.scatter_add_(1, lower.long(), (1 - w_upper) * valid)
    labels.scatter_add_(1, upper.long(), w_upper * valid)
    ce = masked_mean(-(labels * prob.clamp_min(1e-8).log()).sum(1, keepdim=True), valid)
    total = masked_mean((coarse - gt).abs(), valid) + ce
    if has_refinement:
        total = total + masked_mean((refined - gt).abs(), valid)
    return total


def report(a, result, summary):
    """Completes a measurement's `result` with the peak RSS and the torch version, then prints it: one JSON
    line with --json, else the line summary(result)."""
    result["peak_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    result["torch_version"] = torch.__version__
    print(json.dumps(result) if a.json else summary(result))


def train_step_benchmark(a, model, params, use_spn):
    """The training step of RunTrainStepBenchmark (src/bench/train_step_benchmark.cc): a clip of --clip frames
    carrying the state (not detached), the losses summed over the clip, one backward, AdamW (lr 1e-3, weight
    decay 1e-4), on random frames with ~1 % sparse points; BatchNorm in training mode."""
    model.train()
    optimizer = torch.optim.AdamW(model.parameters(), lr=1e-3, weight_decay=1e-4)
    H, W, B = a.height, a.width, a.batch
    K = torch.tensor([[0.9 * W, 0, 0.5 * (W - 1)], [0, 0.9 * W, 0.5 * (H - 1)], [0, 0, 1]]).unsqueeze(0).repeat(B, 1, 1)
    step_ms, step_cpu_ms = [], []
    for s in range(a.warmup + a.frames):
        torch.manual_seed(s)
        clip = []
        for t in range(a.clip):
            rgb = torch.rand(B, 3, H, W)
            gt = torch.rand(B, 1, H, W) * (0.8 * (D_MAX - D_MIN)) + D_MIN + 0.1 * (D_MAX - D_MIN)
            sparse = torch.where(torch.rand(B, 1, H, W) < 0.01, gt, torch.zeros_like(gt))
            pose = torch.eye(4).unsqueeze(0).repeat(B, 1, 1)
            pose[:, 0, 3] = 0.02 * t
            clip.append((rgb, sparse, pose, gt))
        start, start_cpu = time.perf_counter(), time.process_time()
        optimizer.zero_grad()
        state, total = None, None
        for rgb, sparse, pose, gt in clip:
            depth, state = model.step(rgb, sparse, K, pose, state)
            loss = rayfusion_loss(model.last_coarse, depth, model.last_prob, gt, use_spn)
            total = loss if total is None else total + loss
        total.backward()
        optimizer.step()
        elapsed, cpu = (time.perf_counter() - start) * 1e3, (time.process_time() - start_cpu) * 1e3
        assert torch.isfinite(total), "non-finite loss"
        if s >= a.warmup:
            step_ms.append(elapsed)
            step_cpu_ms.append(cpu)
    result = {"impl": "python_eager", "measurement": "train_step", "variant": a.variant, "height_px": H,
              "width_px": W, "clip_length": a.clip, "batch_size": B, "threads": torch.get_num_threads(),
              "parameters": params, "step_ms": step_ms, "median_ms": statistics.median(step_ms),
              "step_cpu_ms": step_cpu_ms}
    report(a, result, lambda r: f"python_eager {a.variant} training step, clip {a.clip} x batch {B} at {H}x{W}, "
                                f"{r['threads']} threads: median {r['median_ms']:.1f} ms/step over {len(step_ms)} steps "
                                f"({', '.join(f'{m:.0f}' for m in step_ms)}), peak RSS {r['peak_rss_mib']:.0f} MiB")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--variant", default="rayfusion", choices=sorted(VARIANTS))
    ap.add_argument("--height", type=int, default=384)
    ap.add_argument("--width", type=int, default=512)
    ap.add_argument("--frames", type=int, default=3)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--train-step", action="store_true",
                    help="time optimiser steps on clips instead (as rayfusion bench --train-step); --frames = steps")
    ap.add_argument("--clip", type=int, default=3, help="--train-step: frames per clip")
    ap.add_argument("--batch", type=int, default=1, help="--train-step: clips per step")
    a = ap.parse_args()
    if a.height % 4 or a.width % 4 or a.height < 4 or a.width < 4:
        ap.error(f"--height {a.height} / --width {a.width}: need multiples of 4 (the C++ padding is not mirrored)")
    torch.set_num_threads(a.threads)
    use_fusion, use_spn, expected = VARIANTS[a.variant]
    torch.manual_seed(1)
    model = RayFusionModel(use_fusion, use_spn).eval()
    params = sum(p.numel() for p in model.parameters())
    assert params == expected, f"{a.variant}: {params} parameters, the C++ model has {expected}"
    if a.train_step:
        train_step_benchmark(a, model, params, use_spn)
        return

    torch.manual_seed(0)
    H, W = a.height, a.width
    K = torch.tensor([[0.9 * W, 0, 0.5 * (W - 1)], [0, 0.9 * W, 0.5 * (H - 1)], [0, 0, 1]]).unsqueeze(0)
    frame_ms, frame_cpu_ms, state = [], [], None
    with torch.inference_mode():
        for f in range(a.warmup + a.frames):
            rgb = torch.rand(1, 3, H, W)
            keep = torch.rand(1, 1, H, W) < 0.01
            sparse = torch.where(keep, torch.rand(1, 1, H, W) * (0.8 * D_MAX) + 0.1, torch.zeros(1, 1, H, W))
            pose = torch.eye(4).unsqueeze(0)
            pose[0, 0, 3] = 0.02 * f
            start, start_cpu = time.perf_counter(), time.process_time()
            depth, state = model.step(rgb, sparse, K, pose, state)
            elapsed, cpu = (time.perf_counter() - start) * 1e3, (time.process_time() - start_cpu) * 1e3
            assert torch.isfinite(depth).all(), "non-finite depth"
            if f >= a.warmup:
                frame_ms.append(elapsed)
                frame_cpu_ms.append(cpu)
    result = {"impl": "python_eager", "variant": a.variant, "height_px": H, "width_px": W,
              "threads": torch.get_num_threads(), "parameters": params, "frame_ms": frame_ms,
              "median_ms": statistics.median(frame_ms) if frame_ms else 0.0,
              # CPU time of all threads per frame: on a shared machine a steadier figure than wall time.
              "frame_cpu_ms": frame_cpu_ms}
    report(a, result, lambda r: f"python_eager {a.variant} {H}x{W}, {r['threads']} threads, torch {torch.__version__}: "
                                f"{params} parameters, median {r['median_ms']:.1f} ms/frame over {len(frame_ms)} frames "
                                f"({', '.join(f'{m:.0f}' for m in frame_ms)}; CPU {', '.join(f'{m:.0f}' for m in frame_cpu_ms)}), peak RSS {r['peak_rss_mib']:.0f} MiB")


if __name__ == "__main__":
    main()
