#!/usr/bin/python3
"""Runs a `rayfusion export` file in Python (python3-torch 1.13) and checks it against C++ numbers.

    /usr/bin/python3 scripts/check_torchscript.py model.pt CASES.pt [--tolerance 1e-5]

CASES.pt is a dict written by C++ with torch::pickle_save (models_torchscript_test writes one):
num_frames, and per frame t rgb_t, sparse_depth_m_t, K_t, cam_to_world_t (the inputs) and depth_m_t,
confidence_t (what the eager C++ model produced). The frames run in order with the state carried,
starting from initial_state(). Prints the largest difference and exits 1 above the tolerance.
Without CASES.pt it prints the file's metadata and runs one all-zero frame (a usage example).
"""
import argparse
import json
import sys

import torch


def load(path):
    extra = {"rayfusion.json": ""}
    module = torch.jit.load(path, map_location="cpu", _extra_files=extra)
    if not extra["rayfusion.json"]:
        sys.exit(f"{path}: no rayfusion.json inside: not written by `rayfusion export`")
    return module, json.loads(extra["rayfusion.json"])


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("model", help="file written by `rayfusion export`")
    parser.add_argument("cases", nargs="?", help="inputs and expected outputs (torch::pickle_save dict)")
    parser.add_argument("--tolerance", type=float, default=1e-5, help="largest allowed absolute difference")
    args = parser.parse_args()

    module, meta = load(args.model)
    b, h, w = meta["batch_size"], meta["height_px"], meta["width_px"]
    print(f"{args.model}: {meta['model_name']}, {b} x {h} x {w}, {meta['num_planes']} planes in "
          f"[{meta['depth_min_m']}, {meta['depth_max_m']}] {meta['units']}, state {meta['state_volume_shape']}")
    state = module.initial_state()
    with torch.no_grad():
        if args.cases is None:
            K = torch.tensor([[w, 0.0, w / 2], [0.0, w, h / 2], [0.0, 0.0, 1.0]]).repeat(b, 1, 1)
            out = module(torch.zeros(b, 3, h, w), torch.zeros(b, 1, h, w), K, torch.eye(4).repeat(b, 1, 1), *state)
            print(f"depth {tuple(out[0].shape)}, confidence {tuple(out[1].shape)}, state {tuple(out[2].shape)}")
            return 0
        cases = torch.load(args.cases)
        worst = 0.0
        for t in range(int(cases["num_frames"])):
            rgb = cases[f"rgb_{t}"]
            if tuple(rgb.shape) != (b, 3, h, w):
                sys.exit(f"{args.cases}: frame {t} is {tuple(rgb.shape)}, the export takes {(b, 3, h, w)}")
            out = module(rgb, cases[f"sparse_depth_m_{t}"], cases[f"K_{t}"], cases[f"cam_to_world_{t}"], *state)
            state = out[2:]
            d_depth = (out[0] - cases[f"depth_m_{t}"]).abs().max().item()
            d_conf = (out[1] - cases[f"confidence_{t}"]).abs().max().item()
            print(f"frame {t}: max |depth diff| {d_depth:.3g} m, max |confidence diff| {d_conf:.3g}")
            worst = max(worst, d_depth, d_conf)
    print(f"max abs difference over {int(cases['num_frames'])} frames: {worst:.3g} (tolerance {args.tolerance:g})")
    return 0 if worst <= args.tolerance else 1


if __name__ == "__main__":
    sys.exit(main())
