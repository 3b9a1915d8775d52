#!/usr/bin/env python3
"""Error against the distance to the nearest sparse sample, per method.

Reads the float32 maps that `rayfusion eval --save-images N` writes into EVAL_DIR/images
(<stem>_depth.npy, <stem>_gt.npy, <stem>_sparse.npy; metres, 0 = none) for one or more eval folders of the
same frames and sparse input, bins every valid ground-truth pixel by its Euclidean distance (pixels) to the
nearest sample, and prints per bin the share of pixels and each method's MAE and mean signed error (bias,
prediction - truth) in mm. Far from every sample is where a model trained at one density meets inputs it
never saw (docs/history/sparsity.md).

  scripts/error_by_sample_distance.py EVAL_DIR [EVAL_DIR ...] [--bins 0,5,10,20,30,45,70] [--json FILE]

Every folder must hold the same stems with the same sparse maps (the same eval.sparse policy and seed), or
the comparison would mix inputs: that is checked. Exit 1 with a message naming the file on bad input.
"""
import argparse
import glob
import json
import os
import sys

import cv2  # python3-opencv (scripts/setup.sh installs it)
import numpy as np


class UserError(Exception):
    pass


def load(path):
    try:
        a = np.load(path)
    except (OSError, ValueError) as e:
        raise UserError(f"{path}: cannot read a .npy map: {e}")
    if a.ndim != 2:
        raise UserError(f"{path}: expected a 2-D map, got shape {a.shape}")
    return a.astype(np.float64)


def distance_to_samples(sparse):
    """Euclidean distance (px) of every pixel to its nearest sample; +inf everywhere without samples."""
    if not (sparse > 0).any():
        return np.full(sparse.shape, np.inf)
    return cv2.distanceTransform((sparse <= 0).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE).astype(np.float64)


def analyse(dirs, edges):
    images = [os.path.join(d, "images") for d in dirs]
    for im in images:
        if not os.path.isdir(im):
            raise UserError(f"{im}: no images folder (run rayfusion eval with --save-images N)")
    stems = sorted(os.path.basename(p)[: -len("_gt.npy")] for p in glob.glob(os.path.join(images[0], "*_gt.npy")))
    if not stems:
        raise UserError(f"{images[0]}: no <stem>_gt.npy maps")
    nb = len(edges)  # the last bin is open: [edges[-1], inf)
    count = np.zeros(nb)
    abs_sum = np.zeros((len(dirs), nb))
    signed_sum = np.zeros((len(dirs), nb))
    for s in stems:
        gt = load(os.path.join(images[0], s + "_gt.npy"))
        sparse = load(os.path.join(images[0], s + "_sparse.npy"))
        bins = np.digitize(distance_to_samples(sparse), edges) - 1
        valid = (gt > 0) & (bins >= 0)
        for k, im in enumerate(images):
            sp = os.path.join(im, s + "_sparse.npy")
            if k > 0 and not np.array_equal(load(sp), sparse):
                raise UserError(f"{sp}: another sparse input than {images[0]} for frame {s}: compare runs of the same input")
            depth = load(os.path.join(im, s + "_depth.npy"))
            if depth.shape != gt.shape:
                raise UserError(f"{im}/{s}_depth.npy: shape {depth.shape}, the ground truth's is {gt.shape}")
            err = depth - gt
            for b in range(nb):
                m = valid & (bins == b)
                if k == 0:
                    count[b] += m.sum()
                abs_sum[k, b] += np.abs(err[m]).sum()
                signed_sum[k, b] += err[m].sum()
    rows = []
    for b in range(nb):
        hi = edges[b + 1] if b + 1 < nb else None
        row = {"from_px": edges[b], "to_px": hi, "pixels": int(count[b]), "share": count[b] / max(count.sum(), 1)}
        for k, d in enumerate(dirs):
            n = max(count[b], 1)
            row[d] = {"mae_mm": abs_sum[k, b] / n * 1e3, "bias_mm": signed_sum[k, b] / n * 1e3}
        rows.append(row)
    total = {d: {"mae_mm": abs_sum[k].sum() / max(count.sum(), 1) * 1e3,
                 "bias_mm": signed_sum[k].sum() / max(count.sum(), 1) * 1e3} for k, d in enumerate(dirs)}
    return {"frames": len(stems), "bins": rows, "all": total}


def print_table(result, dirs):
    names = [os.path.basename(os.path.normpath(d)) for d in dirs]
    print(f"{result['frames']} frames; MAE / bias (prediction - truth) in mm by distance to the nearest sample")
    print("| distance px | pixels | " + " | ".join(names) + " |")
    print("|---|---|" + "---|" * len(names))
    for r in result["bins"]:
        span = f"{r['from_px']:g}-{r['to_px']:g}" if r["to_px"] is not None else f">= {r['from_px']:g}"
        cells = [f"{r[d]['mae_mm']:.1f} / {r[d]['bias_mm']:+.1f}" for d in dirs]
        print(f"| {span} | {100 * r['share']:.1f} % | " + " | ".join(cells) + " |")
    print("| all | 100 % | " + " | ".join(f"{result['all'][d]['mae_mm']:.1f} / {result['all'][d]['bias_mm']:+.1f}"
                                      for d in dirs) + " |")


def main(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("dirs", nargs="+", metavar="EVAL_DIR")
    p.add_argument("--bins", default="0,5,10,20,30,45,70", help="bin edges in pixels, increasing, from 0")
    p.add_argument("--json", help="also write the figures to this JSON file")
    a = p.parse_args(argv)
    try:
        try:
            edges = [float(x) for x in a.bins.split(",")]
        except ValueError:
            raise UserError(f"--bins {a.bins!r}: comma-separated numbers expected")
        if not edges or edges[0] != 0 or any(b <= c for c, b in zip(edges, edges[1:])):
            raise UserError(f"--bins {a.bins!r}: increasing edges starting at 0 expected")
        result = analyse(a.dirs, edges)
        print_table(result, a.dirs)
        if a.json:
            tmp = a.json + ".tmp"
            with open(tmp, "w") as f:
                json.dump(result, f, indent=1)
            os.replace(tmp, a.json)
    except UserError as e:
        print(f"error_by_sample_distance.py: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
