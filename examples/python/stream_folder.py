#!/usr/bin/python3
"""Streams a recording in RayFusion's `folder` layout through a `rayfusion export` file (TorchScript) with
Debian's PyTorch (python3-torch) and OpenCV (python3-opencv), carrying the fused state from frame to frame as
the C++ library does, and writes each depth as OUT_DIR/<stem>.npy (float32 metres).

    /usr/bin/python3 examples/python/stream_folder.py model_export.pt RECORDING OUT_DIR

The export's forward(rgb, sparse_depth_m, K, cam_to_world, state_volume, state_cam_to_world, state_valid)
returns (depth_m, confidence, state_volume, state_cam_to_world, state_valid); the first frame passes
initial_state(). As in the C++ library, a frame without a pose, or whose camera moved more than
eval.max_pose_jump_m from the previous frame, starts from initial_state() (runs single-view). Frames must
have the export's size: unlike the C++ API this script does not apply the config's data.resize.
"""
import json
import pathlib
import re
import sys

import cv2
import numpy as np
import torch


def read_metres(png):  # uint16 millimetres -> float32 metres, 0 = none
    return cv2.imread(str(png), cv2.IMREAD_UNCHANGED).astype(np.float32) * np.float32(1.0 / 1000.0)


def main(export, root, out):
    extra = {"rayfusion.json": "", "config.yaml": ""}
    model = torch.jit.load(export, map_location="cpu", _extra_files=extra)
    meta = json.loads(extra["rayfusion.json"])
    jump = re.search(r"^\s*max_pose_jump_m:\s*(\S+)", extra["config.yaml"].decode(), re.M)
    max_jump_m = float(jump.group(1)) if jump else 1.0
    K = torch.from_numpy(np.loadtxt(root / "K.txt", dtype=np.float64).astype(np.float32)).reshape(1, 3, 3)
    stems = sorted((p.stem for p in (root / "rgb").iterdir()), key=lambda s: (len(s), s))
    poses = np.loadtxt(root / "poses.txt").reshape(-1, 4, 4) if (root / "poses.txt").exists() else None
    out.mkdir(parents=True, exist_ok=True)
    state, previous_t = None, None
    with torch.no_grad():
        for i, stem in enumerate(stems):
            rgb_path = root / "rgb" / f"{stem}.png"
            bgr = cv2.imread(str(rgb_path if rgb_path.exists() else rgb_path.with_suffix(".jpg")), cv2.IMREAD_COLOR)
            if bgr.shape[:2] != (meta["height_px"], meta["width_px"]):
                sys.exit(f"{stem}: frame is {bgr.shape[1]}x{bgr.shape[0]}, the export takes "
                         f"{meta['width_px']}x{meta['height_px']}")
            rgb = torch.from_numpy(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)).permute(2, 0, 1)[None].float() / 255.0
            sparse = torch.from_numpy(read_metres(root / "sparse" / f"{stem}.png"))[None, None]
            pose = np.eye(4) if poses is None else poses[i].copy()
            u, _, vt = np.linalg.svd(pose[:3, :3])  # re-orthonormalised, as the C++ readers do
            pose[:3, :3] = u @ vt
            t = pose[:3, 3]
            if poses is None or previous_t is None or np.linalg.norm(t - previous_t) > max_jump_m:
                state = model.initial_state()  # no previous frame to fuse: single-view
            previous_t = None if poses is None else t
            cam_to_world = torch.from_numpy(pose.astype(np.float32))[None]
            depth, _, *state = model(rgb, sparse, K, cam_to_world, *state)
            np.save(out / f"{stem}.npy", depth[0, 0].numpy().astype(np.float32))
            print(f"{stem}: {tuple(depth.shape[2:])}")


if __name__ == "__main__":
    if len(sys.argv) != 4:
        sys.exit("usage: stream_folder.py EXPORT.pt RECORDING OUT_DIR")
    main(sys.argv[1], pathlib.Path(sys.argv[2]), pathlib.Path(sys.argv[3]))
