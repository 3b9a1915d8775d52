#!/usr/bin/env python3
"""The project's one source of figures: collected run JSON -> docs/results.md and the README's results block.

  results.py collect NAME SOURCE --table T --row LABEL --command CMD [options]
      SOURCE is an eval folder (its metrics.json is read) or a JSON file (a metrics.json, the bench.json of
      scripts/bench.sh, or one `rayfusion bench --json` result). Writes docs/results/runs/NAME.json: the
      source's JSON with the fields commit, date, command, table, row, seq and source added (and
      train_command, note where given). Collecting the same NAME again replaces that file and keeps the row's
      place in its table.
  results.py render
      Reads every docs/results/runs/*.json and rewrites docs/results.md (every table with all its columns, and
      the distance bands where a run has them) and the README.md block between <!-- results:begin --> and
      <!-- results:end --> (the compact tables). Rendering twice gives the same bytes.

Both take --root DIR (default: the repository holding this script) to work on a copy. Files are written
atomically (a temporary file in the same folder, then renamed). Units: a metrics.json states its own
(`units`: m and 1/m, or mm and 1/km); each table converts to the units it is shown in.
"""
import argparse
import csv
import datetime
import json
import math
import os
import re
import subprocess
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from figures import slope  # noqa: E402 (the scripts folder)

BEGIN = "<!-- results:begin -->"
END = "<!-- results:end -->"

# The tables, in the order they are rendered. kind: metrics (a metrics.json of `rayfusion eval`), bench (the
# bench.json of scripts/bench.sh), bench_single (one `rayfusion bench --json` result). units: what the
# distances are shown in (mm: mm and 1/km; m: m and 1/m). readme: also a compact table in the README.
TABLES = [
    dict(id="walk", kind="metrics", units="mm", readme=True,
         title="Real walk (HoloLens 2), held-out frames 150-199",
         about="The recording of the sample data folder in the ScanNet layout (540x360 colour, dense "
               "time-of-flight depth as ground truth), resized to 270x180 at load. The model trains on frames "
               "0-139 (`configs/hololens.yaml`, 30 minutes on the CPU by `scripts/demo.sh --real`) and is scored "
               "on frames 150-199, which it never saw. The sparse input is the row's number of random ground-truth "
               "pixels per frame (other pixels every frame), the same for every method; the fused rows and the \"carried samples\" "
               "fills also use the previous 10 frames' samples, reprojected with the poses "
               "(`model.sample_accumulation.max_age_frames: 10` in the recipe). Neighbour fill: the inverse-distance "
               "blend of the samples around each pixel (`--baseline neighbours`), which the recipe's learnt gate falls "
               "back to far from the samples. Per-image metrics averaged over the frames.",
         collect="`scripts/demo.sh --real`, then `scripts/results_collect_demo.sh --real`"),
    dict(id="walk_bands", kind="metrics", units="mm", readme=False,
         title="Real walk by distance band",
         about="The walk's checkpoint at 300 points (fused rows and the carried fills: with the previous 10 "
               "frames' samples, as the recipe runs), scored per distance band (`eval.distance_bands_m: "
               "[0, 1.5, 2.5, 10]`, metrics pooled over each band's pixels in all frames). The D_t row scores the "
               "regression's depth before NLSPN (`eval.output=coarse`).",
         collect="an eval folder of `rayfusion eval --config configs/hololens.yaml ...` (the config sets the bands)"),
    dict(id="walk_keypoints", kind="metrics", units="mm", readme=False,
         title="Real walk with VIO-like input (keypoints)",
         about="300 points at image corners that have valid depth (`data.eval_sparse.policy=keypoints`, OpenCV "
               "corners at least 8 px apart), fed to the walk's checkpoint, which trained on random points.",
         collect="an eval folder of `rayfusion eval ... data.eval_sparse.policy=keypoints`"),
    dict(id="walk_reset_off", kind="metrics", units="mm", readme=False,
         title="Real walk without NLSPN's reset to the sparse input",
         about="The walk's checkpoint evaluated with `model.spn.reset_sparse=false` (it trained with the reset "
               "on, the default), at 300, 100 and 30 points: compare with the fused rows of the walk's table.",
         collect="an eval folder of `rayfusion eval ... model.spn.reset_sparse=false`"),
    dict(id="kitti", kind="metrics", units="mm", readme=True, default_condition="the whole sweep",
         title="KITTI (real LiDAR), held-out stems 36-45 of both cameras",
         about="KITTI raw drive 2011_09_26_drive_0009_sync in the depth-completion layout, both colour cameras, "
               "resized to 621x188 at load. The sparse input is each frame's own LiDAR sweep; the benchmark-style "
               "accumulated ground truth is scored on every GT pixel. The model trains on stems 5-35 for 60 "
               "minutes (`configs/kitti_real.yaml`, `scripts/demo.sh --kitti`) and its last checkpoint is scored; "
               "the model rows run with NLSPN's reset to the raw sweep off (`model.spn.reset_sparse=false`). "
               "25 % and 10 %: that share of each sweep's points (`data.eval_sparse.keep_share`).",
         collect="`scripts/demo.sh --kitti`, then `scripts/results_collect_demo.sh --kitti`"),
    dict(id="kitti_reset_on", kind="metrics", units="mm", readme=False,
         title="KITTI with NLSPN's reset on, and the regression alone",
         about="The KITTI checkpoint as it trained, with NLSPN's reset to the raw sweep on (the default), and "
               "the regression's depth before NLSPN (`eval.output=coarse`), at 621x188.",
         collect="an eval folder of `rayfusion eval --config configs/kitti_real.yaml --checkpoint ...` (the reset is on by default)"),
    dict(id="kitti_thin_reset_on", kind="metrics", units="mm", readme=False,
         title="KITTI at a quarter and a tenth of the LiDAR, reset on, with IP-Basic",
         about="The KITTI checkpoint with NLSPN's reset on, fed 25 % and 10 % of each sweep's points "
               "(`data.eval_sparse.keep_share`), beside nearest fill and IP-Basic at the same shares.",
         collect="eval folders of `rayfusion eval ... data.eval_sparse.keep_share=0.25` (and 0.1)"),
    dict(id="kitti_full_size", kind="metrics", units="mm", readme=False,
         title="KITTI at full size (1242x375)",
         about="The KITTI checkpoint (trained at 621x188) evaluated on the full frames (`data.resize.factor=1`), "
               "NLSPN's reset on and off, beside the baselines at full size.",
         collect="eval folders of `rayfusion eval ... data.resize.factor=1`"),
    dict(id="demo", kind="metrics", units="m", readme=True,
         title="Synthetic demo, held-out test rooms",
         about="Procedural rooms rendered by `rayfusion generate` (`configs/synthetic.yaml`: 128x96 frames, 100 "
               "random points per frame), trained from scratch for 10 minutes by `scripts/demo.sh`, scored on the "
               "test rooms it never saw. MAE / RMSE in m, iMAE / iRMSE in 1/m.",
         collect="`scripts/demo.sh`, then `scripts/results_collect_demo.sh --synthetic`"),
    dict(id="speed", kind="bench", units=None, readme=True,
         title="Speed",
         about="One row per `scripts/bench.sh` run (out/bench/bench.json): the machine's sgemm rate; 384x512 "
               "inference of the full model per frame with the fused state carried, fp32 and bf16 alternating; "
               "the profiled frame; the eager PyTorch twin (`scripts/reference_model.py`) on the same frame; "
               "`rayfusion train` end to end at 176x256 and 384x512 crops against the twin's step measured in "
               "the same rounds. Times in ms.",
         collect="`scripts/bench.sh`, then `scripts/results_collect_demo.sh --bench`"),
    dict(id="soak", kind="soak", units=None, readme=True,
         title="Memory over long runs",
         about="`scripts/soak.sh` (out/soak/soak.csv): 2,000 training steps on the synthetic config, then "
               "`rayfusion eval` over one generated 1,000-frame sequence (fused state carried) and `rayfusion "
               "infer` over the same frames as a folder recording; each process's resident (and peak) memory "
               "sampled every 2 s. First and last values after warm-up (the first 20 %), and the least-squares "
               "slope; flat = slope below 1 % of the RSS per 1,000 steps or frames.",
         collect="`scripts/soak.sh`, then `scripts/results_collect_demo.sh --soak`"),
    dict(id="cost_vs_size", kind="sizes", units=None, readme=False,
         title="Cost against size",
         about="`scripts/bench.sh --sizes` (out/bench/cost_vs_size.jsonl): per-frame inference (fp32, the fused "
               "state carried, median of 3 frames) and one training step (2-frame clip, batch 1, median of 2) "
               "at four sizes and D = 16 and 32 planes; then the exponent k of a log-log fit of time and peak RSS "
               "against the pixel count (1.0 = linear in the pixels).",
         collect="`scripts/bench.sh --sizes`, then `scripts/results_collect_demo.sh --sizes`"),
    dict(id="speed_single", kind="bench_single", units=None, readme=False,
         title="Single speed measurements (rayfusion bench --json)",
         about="One `rayfusion bench --json` measurement per row (median over its timed frames or steps).",
         collect="`build/rayfusion bench ... --json > FILE`, then `scripts/results.sh collect NAME FILE "
                 "--table speed_single ...`"),
]
TABLE_BY_ID = {t["id"]: t for t in TABLES}
ADDED_FIELDS = ("commit", "date", "command", "table", "row", "seq", "source", "train_command", "note")

# Metres (or 1/m) per unit.
TO_BASE = {"m": 1.0, "mm": 1e-3, "1/m": 1.0, "1/km": 1e-3}
DIST_UNIT = {"mm": "mm", "m": "m"}
INV_UNIT = {"mm": "1/km", "m": "1/m"}


class UserError(Exception):
    pass


# ---------------------------------------------------------------------------------------------- helpers

def default_root():
    return os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def atomic_write(path, text):
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix="." + os.path.basename(path) + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def runs_dir(root):
    return os.path.join(root, "docs", "results", "runs")


def load_json(path):
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except OSError as e:
        raise UserError(f"{path}: cannot read: {e.strerror}")
    except json.JSONDecodeError as e:
        raise UserError(f"{path}: not JSON: {e}")


def num(x, digits):
    if x is None:
        return "-"
    return f"{x:.{digits}f}"


def band_label(r):
    def g(v):
        return f"{v:g}"
    return f"{g(r[0])}-{g(r[1])} m"


def convert(value, src_unit, dst_unit):
    if value is None:
        return None
    return value * TO_BASE[src_unit] / TO_BASE[dst_unit]


def md_cell(text):
    return str(text).replace("|", "\\|").replace("\n", " ")


def table_lines(header, rows):
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(md_cell(c) for c in row) + " |" for row in rows]
    return out


# ---------------------------------------------------------------------------------------------- collect

SOAK_COLUMNS = ["curve", "unit", "first_mib", "last_mib", "slope_mib_per_1000", "flat"]


def read_soak_csv(path):
    """scripts/soak.sh's soak.csv as a document: {"soak": [one dict a curve]}."""
    try:
        with open(path, encoding="utf-8", newline="") as f:
            rows = list(csv.reader(f))
    except OSError as e:
        raise UserError(f"{path}: cannot read: {e.strerror}")
    if not rows or rows[0] != SOAK_COLUMNS:
        raise UserError(f"{path}: not a scripts/soak.sh soak.csv (its header must be {','.join(SOAK_COLUMNS)})")
    curves = []
    for n, row in enumerate(rows[1:], 2):
        if len(row) != len(SOAK_COLUMNS):
            raise UserError(f"{path}: line {n}: {len(row)} fields, expected {len(SOAK_COLUMNS)}")
        c = dict(zip(SOAK_COLUMNS, row))
        try:
            for k in ("first_mib", "last_mib", "slope_mib_per_1000"):
                c[k] = float(c[k])
        except ValueError:
            raise UserError(f"{path}: line {n}: a non-number among first_mib, last_mib, slope_mib_per_1000")
        c["flat"] = c["flat"] == "True"
        curves.append(c)
    if not curves:
        raise UserError(f"{path}: no curves")
    return {"soak": curves}


def read_sizes_jsonl(path):
    """scripts/bench.sh --sizes' cost_vs_size.jsonl as a document: {"sizes": [one bench result a line]}."""
    rows = []
    try:
        with open(path, encoding="utf-8") as f:
            for n, line in enumerate(f, 1):
                if not line.strip():
                    continue
                try:
                    rec = json.loads(line)
                except json.JSONDecodeError as e:
                    raise UserError(f"{path}: line {n}: not JSON: {e}")
                if rec.get("kind") in ("size_inference", "size_train"):
                    r = dict(rec.get("result", {}), kind=rec["kind"])
                    for k in ("height_px", "width_px", "num_planes", "median_ms", "peak_rss_mib"):
                        if not isinstance(r.get(k), (int, float)):
                            raise UserError(f"{path}: line {n}: no number '{k}'")
                    rows.append(r)
    except OSError as e:
        raise UserError(f"{path}: cannot read: {e.strerror}")
    if not rows:
        raise UserError(f"{path}: no size_inference or size_train lines (is it scripts/bench.sh --sizes' output?)")
    return {"sizes": rows}


def kind_of(doc):
    if isinstance(doc, dict) and isinstance(doc.get("sizes"), list):
        return "sizes"
    if isinstance(doc, dict) and isinstance(doc.get("soak"), list):
        return "soak"
    if isinstance(doc, dict) and "runs" in doc and "sgemm_gflops" in doc:
        return "bench"
    if isinstance(doc, dict) and all(k in doc for k in ("mae", "rmse", "imae", "irmse")):
        return "metrics"
    if isinstance(doc, dict) and "median_ms" in doc:
        return "bench_single"
    return None


def check_metrics(doc, path):
    units = doc.get("units")
    if not isinstance(units, dict):
        raise UserError(f"{path}: no 'units' field (which units are mae, rmse, imae, irmse in?)")
    for key, allowed in (("mae", ("m", "mm")), ("rmse", ("m", "mm")), ("imae", ("1/m", "1/km")),
                         ("irmse", ("1/m", "1/km"))):
        if units.get(key) not in allowed:
            raise UserError(f"{path}: units.{key} is {units.get(key)!r}, expected one of {', '.join(allowed)}")


def git_commit(root):
    try:
        out = subprocess.run(["git", "-C", root, "rev-parse", "--short", "HEAD"], capture_output=True,
                             text=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        raise UserError(f"{root}: git rev-parse --short HEAD failed (not a git checkout?): give --commit")
    return out.stdout.strip()


def cmd_collect(args):
    root = os.path.abspath(args.root)
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", args.name):
        raise UserError(f"NAME {args.name!r}: letters, digits, '_', '.', '-' only")
    table = TABLE_BY_ID.get(args.table)
    if table is None:
        raise UserError(f"--table {args.table!r} is not a table; known: {', '.join(TABLE_BY_ID)}")
    source = args.source
    path = os.path.join(source, "metrics.json") if os.path.isdir(source) else source
    if not os.path.isfile(path):
        raise UserError(f"{path}: no such file (an eval folder with metrics.json, or a JSON file)")
    doc = (read_soak_csv(path) if path.endswith(".csv") else
           read_sizes_jsonl(path) if path.endswith(".jsonl") else load_json(path))
    kind = kind_of(doc)
    if kind is None:
        raise UserError(f"{path}: neither a metrics.json, a scripts/bench.sh bench.json, a rayfusion bench "
                        "--json result nor a scripts/soak.sh soak.csv")
    if kind != table["kind"]:
        raise UserError(f"{path}: a {kind} file, but table {table['id']} holds {table['kind']} files")
    if kind == "metrics":
        check_metrics(doc, path)
        if args.no_bands:
            doc.pop("distance_bands", None)
    if args.date is not None:
        if not re.fullmatch(r"\d{4}-\d{2}-\d{2}", args.date):
            raise UserError(f"--date {args.date!r}: expected YYYY-MM-DD")
        date = args.date
    else:
        date = datetime.datetime.fromtimestamp(os.path.getmtime(path), datetime.timezone.utc).strftime("%Y-%m-%d")
    commit = args.commit if args.commit is not None else git_commit(root)
    if not commit:
        raise UserError("--commit is empty")

    out_dir = runs_dir(root)
    target = os.path.join(out_dir, args.name + ".json")
    seq = None
    if os.path.exists(target):
        seq = load_json(target).get("seq")
    if not isinstance(seq, int):
        seqs = []
        if os.path.isdir(out_dir):
            for f in sorted(os.listdir(out_dir)):
                if f.endswith(".json"):
                    s = load_json(os.path.join(out_dir, f)).get("seq")
                    if isinstance(s, int):
                        seqs.append(s)
        seq = max(seqs, default=0) + 1

    for k in ADDED_FIELDS:
        doc.pop(k, None)
    src_abs = os.path.abspath(path)
    doc.update(commit=commit, date=date, command=args.command, table=table["id"], row=args.row, seq=seq,
               source=os.path.relpath(src_abs, root) if src_abs.startswith(root + os.sep) else src_abs)
    if args.train_command:
        doc["train_command"] = args.train_command
    if args.note:
        doc["note"] = args.note
    atomic_write(target, json.dumps(doc, indent=1, sort_keys=True) + "\n")
    print(f"collected {os.path.relpath(target, root)}: table {table['id']}, row '{args.row}', "
          f"commit {commit}, date {date}")


# ---------------------------------------------------------------------------------------------- render

def load_runs(root):
    out_dir = runs_dir(root)
    runs = []
    if os.path.isdir(out_dir):
        for f in sorted(os.listdir(out_dir)):
            if not f.endswith(".json") or f.startswith("."):
                continue
            p = os.path.join(out_dir, f)
            doc = load_json(p)
            for k in ("table", "row", "command", "commit", "date"):
                if k not in doc:
                    raise UserError(f"{p}: no '{k}' field (collect it with scripts/results.sh collect)")
            if doc["table"] not in TABLE_BY_ID:
                raise UserError(f"{p}: table {doc['table']!r} is not a table; known: {', '.join(TABLE_BY_ID)}")
            doc["_name"] = f[:-5]
            runs.append(doc)
    by_table = {t["id"]: [] for t in TABLES}
    for r in runs:
        by_table[r["table"]].append(r)
    for rows in by_table.values():
        rows.sort(key=lambda r: (r.get("seq") if isinstance(r.get("seq"), int) else 1 << 60, r["_name"]))
    return by_table


def metric_values(run, units):
    """mae, rmse, imae, irmse of a run (or of one of its bands) in the table's units."""
    src = run["units"]
    d, i = DIST_UNIT[units], INV_UNIT[units]
    return {
        "mae": convert(run.get("mae"), src["mae"], d), "rmse": convert(run.get("rmse"), src["rmse"], d),
        "imae": convert(run.get("imae"), src["imae"], i), "irmse": convert(run.get("irmse"), src["irmse"], i),
    }


def digits(units):
    """Decimals of (MAE / RMSE, iMAE / iRMSE): 0.1 mm and 0.01 1/km, or 0.1 mm and 0.1 1/km in m and 1/m."""
    return (1, 2) if units == "mm" else (4, 4)


def footnotes(rows, notes=True):
    """The commands (one a row), the training commands and (in docs/results.md) the notes under a table."""
    lines = [""]
    for n, r in enumerate(rows, 1):
        lines.append(f"{n}. `{r['command']}`")
    groups = {}
    for key in ("train_command", "note"):
        groups[key] = []
        for n, r in enumerate(rows, 1):
            v = r.get(key)
            if not v:
                continue
            for g in groups[key]:
                if g[0] == v:
                    g[1].append(n)
                    break
            else:
                groups[key].append((v, [n]))
    for v, ns in groups["train_command"]:
        lines += ["", f"{rows_label(ns)}: the model was trained by `{v}`."]
    for v, ns in groups["note"] if notes else []:
        lines += ["", f"{rows_label(ns)}: {v}"]
    return lines


def rows_label(ns):
    return ("Row " if len(ns) == 1 else "Rows ") + span(ns)


def span(ns):
    parts, start, prev = [], ns[0], ns[0]
    for n in ns[1:] + [None]:
        if n is not None and n == prev + 1:
            prev = n
            continue
        parts.append(f"{start}" if start == prev else f"{start}-{prev}")
        if n is not None:
            start = prev = n
    return ", ".join(parts)


def run_table(header, rows, cells, notes=True):
    """A table of runs: each row's own cells (cells(run)), then its date, commit and command number; then the
    footnotes. Every table of results.md and the README is drawn by this one renderer."""
    body = [cells(r) + [r["date"], r["commit"], f"[{n}]"] for n, r in enumerate(rows, 1)]
    return table_lines(header + ["date", "commit", "command" if notes else "cmd"], body) + footnotes(rows, notes)


def metric_cells(run, units):
    """MAE, RMSE, iMAE and iRMSE of a run (or of one of its bands) in the table's units, as shown."""
    dd, di = digits(units)
    v = metric_values(run, units)
    return [num(v["mae"], dd), num(v["rmse"], dd), num(v["imae"], di), num(v["irmse"], di)]


def metric_header(units, form="{} ({})"):
    """The four metrics' column heads with their units: "MAE (mm)", or "MAE mm" with form="{} {}"."""
    d, i = DIST_UNIT[units], INV_UNIT[units]
    return [form.format(name, unit) for name, unit in (("MAE", d), ("RMSE", d), ("iMAE", i), ("iRMSE", i))]


def render_metrics_full(t, rows):
    u = t["units"]
    header = ["row"] + metric_header(u) + ["REL", "δ<1.25", "δ<1.25²", "δ<1.25³", "frames", "s/frame", "peak RSS (MiB)"]
    lines = run_table(header, rows, lambda r: [r["row"]] + metric_cells(r, u) + [
        num(r.get("rel"), 4), num(r.get("delta1"), 4), num(r.get("delta2"), 4), num(r.get("delta3"), 4),
        str(r.get("frames", "-")), num(r.get("time_per_frame_s"), 3), num(r.get("peak_rss_mib"), 0)])
    banded = [(n, r) for n, r in enumerate(rows, 1) if r.get("distance_bands")]
    if banded:
        lines += ["", "By distance band (pooled over each band's pixels in all frames):", ""]
        bheader = ["row", "band"] + metric_header(u) + ["REL", "δ<1.25", "frames", "valid pixels"]
        bbody = []
        for n, r in banded:
            for b in r["distance_bands"]:
                bbody.append([f"{r['row']} [{n}]", band_label(b["range_m"])] +
                             metric_cells(dict(b, units=r["units"]), u) +
                             [num(b.get("rel"), 4), num(b.get("delta1"), 4), str(b.get("frames", "-")),
                              str(b.get("valid_pixels", "-"))])
        lines += table_lines(bheader, bbody)
    return lines


def split_row(label, default):
    """A row label "method, condition" as (method, condition); a label without a condition has `default`."""
    method, _, condition = label.partition(", ")
    return method, condition or default


def command_units(command):
    """A command's words, with an option and its value ("--output DIR") kept as one unit."""
    words, units = command.split(), []
    while words:
        w = words.pop(0)
        units.append(w + " " + words.pop(0) if w in ("--output", "-o", "--save-images") and words else w)
    return units


def command_change(first, other):
    """What `other` changes in `first`, in words: the words it adds, its output folder, the words it drops
    (the image option aside: it does not change a figure)."""
    a, b = command_units(first), command_units(other)
    added = [w for w in b if w not in a and not w.startswith(("--output ", "-o "))]
    dropped = [w for w in a if w not in b and not w.startswith(("--output ", "-o ", "--save-images "))]
    out = [w.split(" ", 1)[1] for w in b if w.startswith(("--output ", "-o ")) and w not in a]
    text = f"+ `{' '.join(added)}`" if added else "the same"
    if dropped:
        text += f" without `{' '.join(dropped)}`"
    return text + (f" into `{out[0]}`" if out else "")


def pivot_metrics_compact(t, rows, default):
    """One line a method, one column a condition (MAE and iMAE): a method's commands as its first column's,
    each other column's as the words it adds to that one."""
    u = t["units"]
    dd, di = digits(u)
    methods, conditions, cell = [], [], {}
    for r in rows:
        m, c = split_row(r["row"], default)
        if m not in methods:
            methods.append(m)
        if c not in conditions:
            conditions.append(c)
        cell[(m, c)] = r
    header = [""] + [f"{c}: MAE {DIST_UNIT[u]} (iMAE {INV_UNIT[u]})" for c in conditions] + ["date", "commit", "cmd"]
    body, notes, trained = [], [""], {}
    for n, m in enumerate(methods, 1):
        runs = [cell.get((m, c)) for c in conditions]
        have = [r for r in runs if r]
        line = [m]
        for r in runs:
            v = metric_values(r, u) if r else None
            line.append(f"{num(v['mae'], dd)} ({num(v['imae'], di)})" if r else "-")
        for key in ("date", "commit"):
            line.append(", ".join(dict.fromkeys(r[key] for r in have)))
        body.append(line + [f"[{n}]"])
        first = have[0]
        others = []
        for c, r in zip(conditions, runs):
            if r and r is not first:
                others.append(f"{c}: {command_change(first['command'], r['command'])}")
        notes.append(f"{n}. `{first['command']}`" + ("; " + "; ".join(others) if others else ""))
        for r in have:
            if r.get("train_command"):
                trained.setdefault(r["train_command"], []).append(n)
    for v, ns in trained.items():
        ns = sorted(set(ns))
        notes += ["", f"{rows_label(ns)}: the model was trained by `{v}`."]
    return table_lines(header, body) + notes


def render_metrics_compact(t, rows):
    # Several conditions of the same methods (densities): a method a line, a condition a column.
    default = t.get("default_condition", "all points")
    split = [split_row(r["row"], default) for r in rows]
    if len({c for _, c in split}) > 1 and len({m for m, _ in split}) < len(rows):
        return pivot_metrics_compact(t, rows, default)
    u = t["units"]
    return run_table([""] + metric_header(u, "{} {}"), rows, lambda r: [r["row"]] + metric_cells(r, u), notes=False)


def bench_summary(doc):
    by = {}
    for line in doc.get("runs", []):
        res = dict(line.get("result", {}))
        if "round" in line:
            res["round"] = line["round"]
        by.setdefault(line.get("kind"), []).append(res)

    def is_main(r):
        return (r.get("variant") == "rayfusion" and (r.get("height_px"), r.get("width_px")) == (384, 512)
                and r.get("num_planes", 16) == 16 and r.get("cpu_allocator", "caching") == "caching")

    s = {"sgemm": doc.get("sgemm_gflops"), "machine": doc.get("machine", {})}
    for p in ("fp32", "bf16"):
        pairs = [r for r in by.get("precision_pair", []) if r.get("precision") == p]
        if not pairs and p == "fp32":
            pairs = [r for r in by.get("inference", []) if is_main(r)]
        s[f"inf_{p}"] = [r["median_ms"] for r in pairs]
        s[f"rss_{p}"] = max((r["peak_rss_mib"] for r in pairs if "peak_rss_mib" in r), default=None)
    prof = [r for r in by.get("profile", []) if is_main(r)]
    s["profile_ms"] = prof[0]["median_ms"] if prof else None
    s["profile_gflops"] = prof[0].get("achieved_gflops") if prof else None
    twin = [r for r in by.get("python_reference", [])
            if (r.get("height_px"), r.get("width_px")) == (384, 512)]
    s["twin_ms"] = twin[0]["median_ms"] if twin else None
    ratios = doc.get("train_e2e_vs_eager_step", {}) or {}
    for crop in ("176x256", "384x512"):
        h, w = map(int, crop.split("x"))
        for p in ("fp32", "bf16"):
            e2e = sorted((r for r in by.get("train_e2e", [])
                          if (r.get("height_px"), r.get("width_px")) == (h, w) and r.get("precision") == p),
                         key=lambda r: r.get("round", 0))
            s[f"e2e_{crop}_{p}"] = [r["ms_per_step"] for r in e2e]
            s[f"e2e_{crop}_{p}_vs"] = ratios.get(f"{p} {crop}")
    s["variants"] = sorted(((r["variant"], r["height_px"], r["width_px"], r.get("num_planes", 16),
                             r.get("cpu_allocator", "caching"), r["median_ms"], r.get("peak_rss_mib"))
                            for r in by.get("inference", []) + by.get("planes", []) + by.get("default_allocator", [])),
                           key=lambda x: (x[0], x[1] * x[2], x[3], x[4]))
    s["train_steps"] = [(r["height_px"], r["width_px"], r.get("clip_length"), r.get("batch_size"),
                         "state detached" if r.get("detach_state") else f"recompute {r.get('recompute', 'none')}",
                         r["median_ms"], r.get("peak_rss_mib")) for r in by.get("train_step", [])]
    return s


def ms_list(xs):
    return ", ".join(f"{x:.0f}" for x in xs) if xs else "-"


def ratio(x):
    return f"{x:.2f}x" if x is not None else "-"


def bench_cells(r):
    s = bench_summary(r)
    m = s["machine"]
    machine = f"{m.get('cpu', '-')}, {m.get('cores', '-')} cores, {m.get('threads', '-')} threads"
    prof = "-" if s["profile_ms"] is None else (
        f"{s['profile_ms']:.0f}" + (f" ({s['profile_gflops']:.0f})" if s["profile_gflops"] is not None else ""))
    return [r["row"], machine, num(s["sgemm"], 0), ms_list(s["inf_fp32"]), ms_list(s["inf_bf16"]),
            f"{num(s['rss_fp32'], 0)} / {num(s['rss_bf16'], 0)}", prof, num(s["twin_ms"], 0),
            f"{ms_list(s['e2e_176x256_fp32'])} / {ms_list(s['e2e_176x256_bf16'])}",
            f"{ratio(s['e2e_176x256_fp32_vs'])} / {ratio(s['e2e_176x256_bf16_vs'])}",
            f"{ms_list(s['e2e_384x512_fp32'])} / {ms_list(s['e2e_384x512_bf16'])}",
            f"{ratio(s['e2e_384x512_fp32_vs'])} / {ratio(s['e2e_384x512_bf16_vs'])}"]


def render_bench_full(t, rows):
    header = ["row", "machine", "sgemm GFLOP/s", "384x512 fp32 ms/frame", "384x512 bf16 ms/frame",
              "peak RSS fp32 / bf16 MiB", "profiled frame ms (GFLOP/s)", "eager twin ms/frame",
              "train 176x256 fp32 / bf16 ms/step", "vs twin fp32 / bf16", "train 384x512 fp32 / bf16 ms/step",
              "vs twin fp32 / bf16"]
    variants, steps = [], []
    for n, r in enumerate(rows, 1):
        s = bench_summary(r)
        for v in s["variants"]:
            size = f"{v[1]}x{v[2]}" + (f" D={v[3]}" if v[3] != 16 else "") + \
                   (f" ({v[4]} allocator)" if v[4] != "caching" else "")
            variants.append([f"[{n}]", v[0], size, f"{v[5]:.0f}", num(v[6], 0)])
        for st in s["train_steps"]:
            steps.append([f"[{n}]", f"{st[0]}x{st[1]}", f"{st[2]} x {st[3]}", st[4], f"{st[5]:.0f}", num(st[6], 0)])
    lines = run_table(header, rows, bench_cells)
    if variants:
        lines += ["", "Inference per variant (fused state carried frame to frame, fp32):", ""]
        lines += table_lines(["run", "variant", "size", "ms/frame", "peak RSS MiB"], variants)
    if steps:
        lines += ["", "Training step on a clip (memory):", ""]
        lines += table_lines(["run", "size", "clip x batch", "graph", "ms/step", "peak RSS MiB"], steps)
    return lines


def render_bench_compact(t, rows):
    header = ["", "sgemm GFLOP/s", "384x512 fp32 ms", "384x512 bf16 ms", "eager twin ms",
              "train 176x256 fp32 ms/step (vs twin)"]

    def cells(r):
        s = bench_summary(r)
        return [r["row"], num(s["sgemm"], 0), ms_list(s["inf_fp32"]), ms_list(s["inf_bf16"]), num(s["twin_ms"], 0),
                f"{ms_list(s['e2e_176x256_fp32'])} ({ratio(s['e2e_176x256_fp32_vs'])})"]
    return run_table(header, rows, cells, notes=False)


def single_what(r):
    what = f"{r.get('variant', '?')} {r.get('height_px', '?')}x{r.get('width_px', '?')}"
    if "clip_length" in r:
        what += f", train step, clip {r['clip_length']} x batch {r.get('batch_size', '?')}"
        if r.get("detach_state"):
            what += ", state detached"
        elif r.get("recompute", "none") != "none":
            what += f", recompute {r['recompute']}"
        if r.get("cpu_training_kernels") is False:
            what += ", LibTorch ops only"
    if r.get("num_planes", 16) != 16:
        what += f", D={r['num_planes']}"
    if r.get("precision"):
        what += f", {r['precision']}"
    if r.get("threads"):
        what += f", {r['threads']} threads"
    return what


def render_single_full(t, rows):
    header = ["row", "measurement", "median ms", "peak RSS MiB", "stages / phases (ms)"]

    def cells(r):
        parts = r.get("stage_ms") or r.get("phase_ms") or {}
        stages = ", ".join(f"{k} {v:.0f}" for k, v in parts.items()) if isinstance(parts, dict) else "-"
        return [r["row"], single_what(r), num(r.get("median_ms"), 0), num(r.get("peak_rss_mib"), 0), stages or "-"]
    return run_table(header, rows, cells)


def render_soak(t, rows, peaks=True):
    """A curve a line (every run's), with its run's date, commit and command; peaks=False leaves the peak-RSS
    curves out (the README's table: they repeat the RSS ones when memory is flat)."""
    header = ["", "first MiB", "last MiB", "slope MiB per 1,000", "flat", "date", "commit", "cmd"]
    body = [[f"{c['curve']} ({r['row']})" if len(rows) > 1 else c["curve"], num(c["first_mib"], 1),
             num(c["last_mib"], 1), f"{num(round(c['slope_mib_per_1000'], 2) + 0.0, 2)} per 1,000 {c['unit']}",
             "yes" if c["flat"] else "**no**", r["date"], r["commit"], f"[{n}]"]
            for n, r in enumerate(rows, 1) for c in r["soak"] if peaks or "peak" not in c["curve"]]
    return table_lines(header, body) + footnotes(rows, notes=False)


def render_sizes(t, rows):
    """Every size and plane count of each run, then the log-log exponents of time and memory in the pixels."""
    names = {"size_inference": "inference, per frame", "size_train": "training step, 2-frame clip"}
    header = ["measure", "size", "D", "ms", "us / pixel", "ns / plane-pixel", "peak RSS MiB", "date", "commit", "cmd"]
    body, fits = [], []
    for n, r in enumerate(rows, 1):
        groups = {}
        for x in sorted(r["sizes"], key=lambda x: (x["kind"], x["num_planes"], x["height_px"] * x["width_px"])):
            px = x["height_px"] * x["width_px"]
            body.append([names[x["kind"]], f"{x['height_px']}x{x['width_px']}", str(x["num_planes"]),
                         num(x["median_ms"], 0), num(x["median_ms"] * 1e3 / px, 2),
                         num(x["median_ms"] * 1e6 / (px * x["num_planes"]), 1), num(x["peak_rss_mib"], 0),
                         r["date"], r["commit"], f"[{n}]"])
            groups.setdefault((x["kind"], x["num_planes"]), []).append(x)
        for (kind, d), xs in groups.items():
            lp = [math.log(x["height_px"] * x["width_px"]) for x in xs]
            fits.append([names[kind], str(d), num(slope(lp, [math.log(x["median_ms"]) for x in xs]), 2),
                         num(slope(lp, [math.log(x["peak_rss_mib"]) for x in xs]), 2), f"[{n}]"])
    lines = table_lines(header, body) + ["", "Growth with the pixel count (log-log fit):", ""]
    lines += table_lines(["measure", "D", "time ~ pixels^k, k", "peak RSS ~ pixels^k, k", "cmd"], fits)
    return lines + footnotes(rows)


FULL = {"metrics": render_metrics_full, "bench": render_bench_full, "bench_single": render_single_full, "soak": render_soak,
        "sizes": render_sizes}
COMPACT = {"metrics": render_metrics_compact, "bench": render_bench_compact,
           "soak": lambda t, rows: render_soak(t, rows, peaks=False)}


def render_results_md(by_table):
    lines = [
        "# Results",
        "",
        "<!-- Generated by scripts/results.sh render from docs/results/runs/*.json: edit those (collect again), "
        "not this file. -->",
        "",
        "Every figure here is rendered by `scripts/results.sh render` from the JSON a run wrote (`metrics.json` "
        "of `rayfusion eval`, `bench.json` of `scripts/bench.sh`), collected into `docs/results/runs/` by "
        "`scripts/results.sh collect`. Each row names its date (the day its JSON was written), the commit whose "
        "code made it and the command (numbered under the table); model rows also name the training command. "
        "A run collected after the fact names the commit that the file times and the git log show held the code "
        "that made it. "
        "Distances in mm and inverse distances in 1/km unless a table says otherwise; REL and δ are fractions; "
        "s/frame is the model's (or baseline's) time per frame and peak RSS the eval process's peak memory. "
        "How to collect and render: [evaluation.md](evaluation.md#results-tables). Earlier, dated figures: "
        "[history/](history/README.md).",
        "",
    ]
    missing = []
    for t in TABLES:
        rows = by_table[t["id"]]
        if not rows:
            missing.append(t)
            continue
        lines += [f"## {t['title']}", "", t["about"], ""]
        lines += FULL[t["kind"]](t, rows)
        lines.append("")
    if missing:
        lines += ["## Not collected", "", "No run JSON has been collected for these tables, so they are not shown:",
                  ""]
        lines += [f"- {t['title']}: {t['collect']}" for t in missing]
        lines.append("")
    return "\n".join(lines)


def render_readme_block(by_table):
    lines = ["", "<!-- Generated by scripts/results.sh render (docs/results/runs/*.json); do not edit by hand. -->"]
    missing = []
    for t in TABLES:
        if not t["readme"]:
            continue
        rows = by_table[t["id"]]
        if not rows:
            missing.append(t)
            continue
        lines += ["", f"**{t['title']}**", ""]
        lines += COMPACT[t["kind"]](t, rows)
    if missing:
        lines += ["", "Not collected, so not shown: " + "; ".join(f"{t['title']} ({t['collect']})" for t in missing)
                  + "."]
    lines.append("")
    return "\n".join(lines)


def cmd_render(args):
    root = os.path.abspath(args.root)
    readme = os.path.join(root, "README.md")
    try:
        with open(readme, encoding="utf-8") as f:
            text = f.read()
    except OSError as e:
        raise UserError(f"{readme}: cannot read: {e.strerror}")
    b, e = text.find(BEGIN), text.find(END)
    if b < 0 or e < 0 or e < b:
        raise UserError(f"{readme}: no block between {BEGIN} and {END}")
    by_table = load_runs(root)
    atomic_write(os.path.join(root, "docs", "results.md"), render_results_md(by_table))
    new = text[:b + len(BEGIN)] + "\n" + render_readme_block(by_table) + text[e:]
    if new != text:
        atomic_write(readme, new)
    shown = sum(1 for t in TABLES if by_table[t["id"]])
    print(f"rendered {shown} of {len(TABLES)} tables ({sum(len(v) for v in by_table.values())} runs) into "
          f"docs/results.md and README.md")


def main(argv):
    p = argparse.ArgumentParser(prog="scripts/results.sh", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="verb", required=True)
    c = sub.add_parser("collect", help="copy a run's JSON into docs/results/runs/NAME.json")
    c.add_argument("name", metavar="NAME")
    c.add_argument("source", metavar="SOURCE", help="an eval folder (its metrics.json) or a JSON file")
    c.add_argument("--table", required=True, help="one of: " + ", ".join(TABLE_BY_ID))
    c.add_argument("--row", required=True, help="the row's label in its table")
    c.add_argument("--command", required=True, help="the command that wrote SOURCE")
    c.add_argument("--train-command", default=None, help="the command that trained the model it scores")
    c.add_argument("--note", default=None, help="a note shown under the table")
    c.add_argument("--commit", default=None, help="default: git rev-parse --short HEAD of --root")
    c.add_argument("--date", default=None, help="YYYY-MM-DD; default: the JSON file's modification day (UTC)")
    c.add_argument("--no-bands", action="store_true", help="leave out the run's distance_bands")
    r = sub.add_parser("render", help="rewrite docs/results.md and the README's results block")
    for q in (c, r):
        q.add_argument("--root", default=default_root(), help="the repository (default: the one holding this script)")
    args = p.parse_args(argv)
    try:
        (cmd_collect if args.verb == "collect" else cmd_render)(args)
    except UserError as e:
        print(f"results: error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
