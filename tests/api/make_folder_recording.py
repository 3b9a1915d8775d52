#!/usr/bin/python3
"""A folder-layout recording (K.txt, rgb/, sparse/, gt/, poses.txt) from one scene of `rayfusion generate`
(ScanNet export layout), for the API and example tests. Colour is written as png so that the C++ and Python
readers decode identical pixels; sparse depth is a fixed grid of the ground truth, in millimetres."""
import argparse
import pathlib

import cv2
import numpy as np

parser = argparse.ArgumentParser()
parser.add_argument("scene", type=pathlib.Path, help="scans/<scene> of a generated dataset")
parser.add_argument("out", type=pathlib.Path)
args = parser.parse_args()

for sub in ("rgb", "sparse", "gt"):
    (args.out / sub).mkdir(parents=True, exist_ok=True)
K = np.loadtxt(args.scene / "intrinsic" / "intrinsic_depth.txt")[:3, :3]
np.savetxt(args.out / "K.txt", K, fmt="%.10g")
frames = sorted((p.stem for p in (args.scene / "color").glob("*.jpg")), key=int)
poses = []
for stem in frames:
    cv2.imwrite(str(args.out / "rgb" / f"{stem}.png"), cv2.imread(str(args.scene / "color" / f"{stem}.jpg")))
    depth_mm = cv2.imread(str(args.scene / "depth" / f"{stem}.png"), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(args.out / "gt" / f"{stem}.png"), depth_mm)
    sparse = np.zeros_like(depth_mm)
    sparse[1::5, 2::7] = depth_mm[1::5, 2::7]
    cv2.imwrite(str(args.out / "sparse" / f"{stem}.png"), sparse)
    poses.append(np.loadtxt(args.scene / "pose" / f"{stem}.txt").reshape(16))
np.savetxt(args.out / "poses.txt", np.array(poses), fmt="%.17g")
