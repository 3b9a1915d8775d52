#!/usr/bin/env python3
"""Figures of scripts/soak.sh: reads OUT/run/log.jsonl (rss_mib every 100 steps) and OUT/*_memory.csv
(/proc samples every 2 s), prints first / last values after warm-up and the least-squares slope per 1,000
steps or frames, writes OUT/soak.csv (one line per curve) and OUT/soak.png."""
import csv
import json
import os
import sys

from figures import pyplot_or_none, slope

WARMUP = 0.2  # share of each curve left out before the slope is fitted


def after_warmup(xs, ys):
    k = int(len(xs) * WARMUP)
    return xs[k:], ys[k:]


def main(out):
    curves = []  # (name, unit of x, xs, ys)
    records = []
    for line in open(os.path.join(out, "run", "log.jsonl")):
        try:
            records.append(json.loads(line))
        except ValueError:
            pass  # a line cut by a kill
    train = [r for r in records if r.get("type") == "train" and "rss_mib" in r]
    curves.append(("training RSS", "steps", [r["step"] for r in train], [r["rss_mib"] for r in train]))
    for name, log_frames in (("eval", None), ("infer", None)):
        path = os.path.join(out, f"{name}_memory.csv")
        if not os.path.exists(path):
            continue
        rows = list(csv.DictReader(open(path)))
        if not rows:
            continue
        # Seconds to frames: the run's frames over its duration (the sampling is uniform in time).
        summary = os.path.join(out, name, "metrics.json" if name == "eval" else "summary.json")
        frames = json.load(open(summary))["frames"] if os.path.exists(summary) else None
        t = [float(r["seconds"]) for r in rows]
        scale = frames / max(t[-1], 1e-9) if frames else 1.0
        unit = "frames" if frames else "seconds"
        curves.append((f"{name} RSS", unit, [x * scale for x in t], [float(r["rss_mib"]) for r in rows]))
        curves.append((f"{name} peak RSS", unit, [x * scale for x in t], [float(r["peak_mib"]) for r in rows]))
    lines = []
    print(f"{'curve':<18} {'first MiB':>10} {'last MiB':>10} {'slope MiB/1000':>15}  verdict")
    for name, unit, xs, ys in curves:
        if len(xs) < 3:
            print(f"{name:<18} too few samples ({len(xs)})")
            continue
        wx, wy = after_warmup(xs, ys)
        s = slope(wx, wy) * 1000.0
        flat = abs(s) <= 0.01 * max(wy)
        print(f"{name:<18} {wy[0]:>10.1f} {wy[-1]:>10.1f} {s:>12.2f} per 1000 {unit}  {'flat' if flat else 'GROWS: a leak to find'}")
        lines.append({"curve": name, "unit": unit, "first_mib": wy[0], "last_mib": wy[-1], "slope_mib_per_1000": s,
                      "flat": flat})
    with open(os.path.join(out, "soak.csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["curve", "unit", "first_mib", "last_mib", "slope_mib_per_1000", "flat"])
        w.writeheader()
        w.writerows(lines)
    plt = pyplot_or_none("soak_report")
    if plt is None:
        return
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
    for name, unit, xs, ys in curves:
        ax = axes[0] if unit == "steps" else axes[1]
        ax.plot(xs, ys, label=name)
    axes[0].set_xlabel("training step")
    axes[1].set_xlabel("frame")
    for ax in axes:
        ax.set_ylabel("MiB")
        ax.grid(True, alpha=0.3)
        ax.legend()
    fig.suptitle("resident memory over long runs (scripts/soak.sh)")
    fig.savefig(os.path.join(out, "soak.png"), dpi=110)
    print(f"wrote {os.path.join(out, 'soak.png')} and soak.csv")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "out/soak")
