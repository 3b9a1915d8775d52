#!/usr/bin/python3
"""Figures of `rayfusion report`, drawn with matplotlib (Debian: python3-matplotlib).

    /usr/bin/python3 scripts/plot_report.py REPORT_DIR

reads REPORT_DIR/report_data.json, which `rayfusion report` writes beside its tables (src/eval/report.h
lists the files), and writes the figures it names there:
  training_curves.png  training loss (log scale) against the step and against wall-clock time; validation
                       MAE against the step
  metrics.png          MAE / RMSE / iMAE / iRMSE of every method, one bar chart each
  per_frame_mae.png    every method's MAE frame by frame along each sequence (where fusion helps or hurts)
  maps_<stem>.png      per frame: RGB, sparse input and GT, then per method the depth, |error| and confidence,
                       at the frames' full resolution with colour bars in metres
Exit codes: 0 done, 3 matplotlib or numpy cannot be imported (the report then keeps its tables only),
1 anything else.
"""
import csv
import json
import os
import sys

try:
    import matplotlib

    matplotlib.use("Agg")  # files only, never a window
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.ticker import MaxNLocator
except ImportError as e:  # the report says so and still writes its tables
    print(f"plot_report.py: {e}: install python3-matplotlib", file=sys.stderr)
    sys.exit(3)

DPI = 100


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def save(fig, path):
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    print(f"wrote {path}")


def no_data(ax, text):
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, color="0.4")


def plot_training(out_dir, data, path):
    train = read_csv(os.path.join(out_dir, data["training_loss"]))
    val = read_csv(os.path.join(out_dir, data["validation"]))
    unit = data["units"].get("validation", "m")
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2), constrained_layout=True)
    steps = [int(r["step"]) for r in train]
    loss = [float(r["loss"]) for r in train]
    elapsed_s = [float(r["elapsed_s"]) for r in train]
    positive = all(v > 0 for v in loss)
    # Minutes read better than seconds past five minutes of training.
    minutes = bool(elapsed_s) and max(elapsed_s) > 300
    times = [t / 60 for t in elapsed_s] if minutes else elapsed_s
    for ax, x, xlabel in ((axes[0], steps, "step"), (axes[1], times, "wall-clock training time (min)" if minutes else
                                                      "wall-clock training time (s)")):
        if train:
            ax.plot(x, loss, color="tab:blue", lw=1.2, marker="." if len(x) < 50 else None)
            if positive:
                ax.set_yscale("log")
        else:
            no_data(ax, "no training records")
        ax.set_xlabel(xlabel)
        if xlabel == "step":
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_ylabel("training loss (sum over the clip, log scale)" if positive else "training loss (sum over the clip)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_title("training loss against step")
    axes[1].set_title("training loss against time")
    ax = axes[2]
    if val:
        vs = [int(r["step"]) for r in val]
        ax.plot(vs, [float(r["mae"]) for r in val], color="tab:red", marker="o", ms=3, label="MAE")
        ax.plot(vs, [float(r["rmse"]) for r in val], color="tab:orange", ls="--", marker="o", ms=3, label="RMSE")
        best = min(range(len(val)), key=lambda i: float(val[i]["mae"]))
        ax.plot([vs[best]], [float(val[best]["mae"])], ls="none", marker="*", ms=12, color="tab:red")
        ax.set_title(f"validation (best MAE {float(val[best]['mae']):.4f} {unit} at step {vs[best]})")
        ax.legend()
    else:
        no_data(ax, "no validation records")
        ax.set_title("validation")
    ax.set_xlabel("step")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_ylabel(f"validation error ({unit})")
    ax.grid(True, alpha=0.3)
    save(fig, path)


def plot_metrics(out_dir, data, path):
    with open(os.path.join(out_dir, data["table"])) as f:
        rows = json.load(f)
    names = data["methods"]
    # The metrics and their labels come from report_data.json (the C++ side's one list of them).
    metrics = [(m["key"], m["label"]) for m in data["metrics"]]
    fig, axes = plt.subplots(1, len(metrics), figsize=(max(12, 2.2 * len(names) + 8), 4.5), constrained_layout=True,
                             squeeze=False)
    axes = axes[0]
    colors = [plt.cm.tab10(i % 10) for i in range(len(names))]
    for ax, (key, label) in zip(axes, metrics):
        values = [float(r.get(key, 0.0)) for r in rows]
        bars = ax.bar(range(len(values)), values, color=colors)
        ax.bar_label(bars, fmt="%.4g", fontsize=7)
        ax.set_xticks(range(len(values)), names, rotation=30, ha="right", fontsize=8)
        ax.set_ylabel(label)
        ax.set_title(label.split(" ")[0] + " (lower is better)")
        ax.grid(True, axis="y", alpha=0.3)
        ax.margins(y=0.15)
    save(fig, path)


def plot_per_frame(out_dir, data, path, max_sequences=6):
    rows = read_csv(os.path.join(out_dir, data["per_frame_mae"]))
    unit = data["units"]["distance"]
    sequences = list(dict.fromkeys(r["sequence"] for r in rows))
    shown = sequences[:max_sequences]
    methods = [m for m in data["methods"] if any(r["method"] == m for r in rows)]
    fig, axes = plt.subplots(len(shown) or 1, 1, figsize=(10, 2.6 * max(len(shown), 1) + 0.6), squeeze=False,
                             constrained_layout=True)
    legend_hollow = {}
    for ax, seq in zip(axes[:, 0], shown):
        for m in methods:
            pts = sorted((int(r["index"]), float(r["mae"]), r["fused"] == "1") for r in rows
                         if r["sequence"] == seq and r["method"] == m)
            if not pts:
                continue
            color = plt.cm.tab10(data["methods"].index(m) % 10)
            ax.plot([p[0] for p in pts], [p[1] for p in pts], color=color, lw=1.2, marker="o", ms=3, label=m)
            # Hollow markers: frames this method ran without a fused state (a sequence's first frame, a pose jump).
            single = [p for p in pts if not p[2]]
            if single and any(p[2] for p in pts):
                ax.plot([p[0] for p in single], [p[1] for p in single], ls="none", marker="o", ms=8, mfc="none",
                        mec=color, label=f"{m}: no fused state" if not legend_hollow.get(m) else None)
                legend_hollow[m] = True
        ax.set_title(f"sequence {seq}")
        ax.set_xlabel("frame index in the sequence")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_ylabel(f"MAE ({unit})")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    if not shown:
        no_data(axes[0, 0], "no scored frames")
    if len(sequences) > len(shown):
        fig.suptitle(f"first {len(shown)} of {len(sequences)} sequences (per_frame_mae.csv has all)")
    save(fig, path)


def valid_range(values, lo=2, hi=98):
    v = values[np.isfinite(values) & (values > 0)]
    if v.size == 0:
        return 0.0, 1.0
    a, b = np.percentile(v, [lo, hi])
    return float(a), float(max(b, a + 1e-3))


def masked(image, valid):
    return np.ma.masked_where(~valid, image)


def plot_maps(frame, path):
    gt = np.load(frame["gt"]) if frame["gt"] else None
    sparse = np.load(frame["sparse"]) if frame["sparse"] else None
    rgb = plt.imread(frame["rgb"]) if frame["rgb"] else None
    methods = [(m["method"], np.load(m["depth"]), np.load(m["confidence"]) if m["confidence"] else None)
               for m in frame["methods"]]
    h, w = methods[0][1].shape
    # One depth range for every panel (the GT's, else the first method's), one error range for every method.
    dmin, dmax = valid_range(gt if gt is not None else methods[0][1])
    errors = [np.where(gt > 0, np.abs(d - gt), 0.0) for _, d, _ in methods] if gt is not None else []
    emax = max([valid_range(e, 0, 98)[1] for e in errors] or [1.0])
    cols, rows = 3, 1 + len(methods)
    # Full resolution: a panel is at least the frame's size in pixels (small frames enlarged to stay readable).
    scale = max(1.0, 240.0 / w)
    panel_w, panel_h = w * scale / DPI, h * scale / DPI
    fig_h = rows * (panel_h + 0.45) + 0.6  # inches: panels, their titles, the figure's title
    fig = plt.figure(figsize=(cols * (panel_w * 1.3 + 0.3), fig_h), dpi=DPI)
    grid = fig.add_gridspec(rows, cols, left=0.02, right=0.95, top=1 - 0.65 / fig_h, bottom=0.01, wspace=0.35,
                            hspace=0.3)
    cmap = plt.get_cmap("turbo").copy()
    cmap.set_bad("black")

    def panel(r, c, image, title, vmin=None, vmax=None, cbar=None, cm=cmap):
        ax = fig.add_subplot(grid[r, c])
        ax.set_title(title, fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
        if image is None:
            no_data(ax, "not saved")
            return
        im = ax.imshow(image, cmap=cm, vmin=vmin, vmax=vmax, interpolation="nearest")
        if cbar:
            fig.colorbar(im, ax=ax, fraction=0.046, pad=0.03).set_label(cbar, fontsize=8)

    panel(0, 0, rgb, "RGB")
    if sparse is not None:
        # Single pixels vanish at this size: each sample grows to a small disc (3x3) for the picture only.
        grown = sparse.copy()
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                shifted = np.roll(np.roll(sparse, dy, 0), dx, 1)
                grown = np.where((grown == 0) & (shifted > 0), shifted, grown)
        panel(0, 1, masked(grown, grown > 0), f"sparse input ({int((sparse > 0).sum())} points)", dmin, dmax, "depth (m)")
    else:
        panel(0, 1, None, "sparse input")
    panel(0, 2, masked(gt, gt > 0) if gt is not None else None, "ground truth", dmin, dmax, "depth (m)")
    for i, (name, depth, confidence) in enumerate(methods, start=1):
        panel(i, 0, masked(depth, depth > 0), f"{name}: depth", dmin, dmax, "depth (m)")
        if gt is not None:
            err = errors[i - 1]
            mae = float(err[gt > 0].mean()) if (gt > 0).any() else 0.0
            panel(i, 1, masked(err, gt > 0), f"{name}: |depth - GT|, MAE {mae:.3f} m", 0.0, emax, "error (m)",
                  plt.get_cmap("inferno").copy())
        else:
            panel(i, 1, None, f"{name}: error (no GT)")
        panel(i, 2, confidence, f"{name}: confidence", 0.0, 1.0, "confidence (0 to 1)",
              plt.get_cmap("viridis"))
    fig.suptitle(f"frame {frame['stem']} ({w} x {h} px); black = no value", fontsize=10, y=1 - 0.15 / fig_h,
                 va="top")
    save(fig, path)


def main():
    if len(sys.argv) != 2:
        print(__doc__, file=sys.stderr)
        return 1
    out_dir = sys.argv[1]
    with open(os.path.join(out_dir, "report_data.json")) as f:
        data = json.load(f)
    figures = data["figures"]
    if "training_curves" in figures:
        plot_training(out_dir, data, os.path.join(out_dir, figures["training_curves"]))
    plot_metrics(out_dir, data, os.path.join(out_dir, figures["metrics"]))
    if "per_frame_mae" in figures:
        plot_per_frame(out_dir, data, os.path.join(out_dir, figures["per_frame_mae"]))
    for frame in data["maps"]:
        if frame["methods"]:
            plot_maps(frame, os.path.join(out_dir, frame["figure"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
