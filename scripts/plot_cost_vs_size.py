#!/usr/bin/env python3
"""Cost against size, from scripts/bench.sh's section 10 (its JSON lines of kinds size_inference and
size_train): prints time and peak RSS per pixel and per plane-pixel at each size and plane count, the
exponent of time and memory against the pixel count (a log-log fit: 1.0 = linear in the pixels), and plots
both.
  scripts/plot_cost_vs_size.py BENCH_LINES.jsonl OUT.png"""
import json
import math
import sys

from figures import pyplot_or_none, slope


def fit_exponent(xs, ys):
    """Least-squares slope of log y against log x."""
    return slope([math.log(x) for x in xs], [math.log(y) for y in ys])


def main(lines_path, png_path):
    rows = {}
    for line in open(lines_path):
        if not line.strip():
            continue
        record = json.loads(line)
        if record["kind"] in ("size_inference", "size_train"):
            rows.setdefault(record["kind"], []).append(record["result"])
    if not rows:
        sys.exit(f"{lines_path}: no size_inference / size_train lines")
    names = {"size_inference": "inference, per frame", "size_train": "training step, 2-frame clip"}
    print("| measure | size | D | ms | us / pixel | ns / plane-pixel | peak RSS MiB | KiB / pixel |")
    print("|---|---|---|---|---|---|---|---|")
    fits = []
    for kind, results in rows.items():
        for r in sorted(results, key=lambda r: (r["num_planes"], r["height_px"] * r["width_px"])):
            px = r["height_px"] * r["width_px"]
            print(f"| {names[kind]} | {r['height_px']}x{r['width_px']} | {r['num_planes']} | {r['median_ms']:.0f} | "
                  f"{1000 * r['median_ms'] / px:.2f} | {1e6 * r['median_ms'] / (px * r['num_planes']):.1f} | "
                  f"{r['peak_rss_mib']:.0f} | {1024 * r['peak_rss_mib'] / px:.2f} |")
        for d in sorted({r["num_planes"] for r in results}):
            same = [r for r in results if r["num_planes"] == d]
            if len(same) < 2:
                continue
            px = [r["height_px"] * r["width_px"] for r in same]
            fits.append((names[kind], d, fit_exponent(px, [r["median_ms"] for r in same]),
                         fit_exponent(px, [r["peak_rss_mib"] for r in same])))
    print("\n| measure | D | time ~ pixels^k, k | peak RSS ~ pixels^k, k |")
    print("|---|---|---|---|")
    for name, d, kt, km in fits:
        print(f"| {name} | {d} | {kt:.2f} | {km:.2f} |")
    plt = pyplot_or_none("plot_cost_vs_size")
    if plt is None:
        return
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
    for kind, results in rows.items():
        for d in sorted({r["num_planes"] for r in results}):
            same = sorted((r for r in results if r["num_planes"] == d), key=lambda r: r["height_px"] * r["width_px"])
            px = [r["height_px"] * r["width_px"] / 1e6 for r in same]
            axes[0].plot(px, [r["median_ms"] for r in same], "o-", label=f"{names[kind]}, D={d}")
            axes[1].plot(px, [r["peak_rss_mib"] for r in same], "o-", label=f"{names[kind]}, D={d}")
    for ax, label in zip(axes, ("ms", "peak RSS, MiB")):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("megapixels")
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("cost against size (scripts/bench.sh --sizes)")
    fig.savefig(png_path, dpi=110)
    print(f"\nwrote {png_path}")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2])
