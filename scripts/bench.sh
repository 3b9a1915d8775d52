#!/usr/bin/env bash
# The benchmarks of the "Speed" table of docs/results.md (scripts/results_collect_demo.sh --bench collects
# out/bench/bench.json), one process per measurement (peak RSS is per process):
#   1. the machine's sgemm GFLOP/s,
#   2. per-frame inference time and peak RSS of every variant at 240x320, 384x512 (ScanNet/VOID) and
#      240x1216 (KITTI), with the fused state carried frame to frame; 384x512 in fp32 and bf16 alternating,
#   3. the 384x512 step profiled: time per stage, top ops, counted GFLOP and achieved GFLOP/s against sgemm,
#      and the same step with LibTorch's default allocator (what the caching allocator buys),
#   4. scaling with the number of depth planes D = 8, 16, 32,
#   5. per-ray against whole-volume attention memory for D = 8, 16, 32 (the D^2 h w against (D h w)^2 terms),
#   6. one training step on a clip (T = 3 frames, batch 1, 240x320: the memory target), keeping the clip's
#      graph, with train.recompute=frame and with the state detached,
#   7. the same network in eager PyTorch (scripts/reference_model.py) at 384x512, for the side-by-side,
#   8. training steps side by side at 176x256 and 384x512 crops (2-frame clips, batch 1): ours in fp32 and
#      bf16 (where the CPU has AVX-512), ours through LibTorch's ops only (system.cpu_training_kernels=false)
#      and the eager PyTorch twin's step (same network, losses, AdamW, clip, batch) in its own process,
#   9. `rayfusion train` end to end over a fixed number of steps at both crops, fp32 and bf16, in rounds
#      interleaved with the eager twin's step,
#  10. cost against size: inference and one training step (2-frame clip, batch 1) at 120x160, 240x320,
#      384x512 and 240x1216 with D = 16 and 32 planes, time and peak RSS per pixel and per plane-pixel, and
#      their plot (out/bench/cost_vs_size.png, scripts/plot_cost_vs_size.py).
# Prints the tables and writes everything to out/bench/bench.json.
#   scripts/bench.sh [--quick | --sizes] [BUILD_DIR]
#     --quick: 384x512 and the profile only; --sizes: sgemm and section 10 only
set -euo pipefail
cd "$(dirname "$0")/.."
QUICK=0
SIZES_ONLY=0
BUILD_DIR=build
for arg in "$@"; do
  case "$arg" in
    --quick) QUICK=1 ;;
    --sizes) SIZES_ONLY=1 ;;
    -*) echo "usage: scripts/bench.sh [--quick | --sizes] [BUILD_DIR]" >&2; exit 2 ;;
    *) BUILD_DIR=$arg ;;
  esac
done
BIN="$BUILD_DIR/rayfusion"
if [[ ! -x "$BIN" ]]; then
  scripts/setup.sh
  cmake --build "$BUILD_DIR" --target rayfusion
fi
THREADS=${RAYFUSION_BENCH_THREADS:-$(nproc)}
OUT=out/bench
mkdir -p "$OUT"
LINES="$OUT/bench.jsonl.partial"
: > "$LINES"
run() {  # run KIND ARGS...: one measurement, its JSON line tagged with KIND
  local kind=$1; shift
  echo "[bench] $kind $*" >&2
  local json
  json=$("$BIN" bench --threads "$THREADS" --json "$@")
  echo "{\"kind\": \"$kind\", \"result\": $json}" >> "$LINES"
}

run sgemm --sgemm
# 10. Cost against size (also alone: --sizes).
cost_vs_size() {
  for d in 16 32; do
    for size in 120x160 240x320 384x512 240x1216; do
      run size_inference --variant rayfusion --height "${size%x*}" --width "${size#*x}" --planes "$d" --frames 3
      run size_train --train-step --height "${size%x*}" --width "${size#*x}" --planes "$d" --clip 2 --batch 1 --frames 2
    done
  done
}
if [[ $SIZES_ONLY = 1 ]]; then
  cost_vs_size
  /usr/bin/python3 scripts/plot_cost_vs_size.py "$LINES" "$OUT/cost_vs_size.png"
  mv "$LINES" "$OUT/cost_vs_size.jsonl"
  exit 0
fi
BF16=$("$BIN" info --json 2> /dev/null | python3 -c "import json, sys; print(json.load(sys.stdin)['system']['bf16'])" || echo no)
SIZES="240x320 384x512 240x1216"
VARIANTS="rayfusion rayfusion_no_spn rayfusion_single_view rayfusion_no_fusion rayfusion_convgru"
if [[ $QUICK = 1 ]]; then SIZES="384x512"; VARIANTS="rayfusion"; fi
for v in $VARIANTS; do
  for size in $SIZES; do
    run inference --variant "$v" --height "${size%x*}" --width "${size#*x}" --frames 3
  done
done
# 2b. 384x512 in fp32 and bf16 (where the CPU has AVX-512) alternating, two rounds: the precision targets
#     side by side under the same drift.
if [[ $BF16 != no ]]; then
  for round in 1 2; do
    for precision in fp32 bf16; do
      run precision_pair --variant rayfusion --height 384 --width 512 --frames 3 --precision "$precision"
    done
  done
fi
run profile --variant rayfusion --height 384 --width 512 --frames 3 --profile
# The same network in eager PyTorch (scripts/reference_model.py), where python3 has torch: the baseline we
# are measured against, run in the same session.
if /usr/bin/python3 -c "import torch" 2> /dev/null; then
  for v in rayfusion; do
    echo "[bench] python eager reference $v 384x512" >&2
    json=$(/usr/bin/python3 scripts/reference_model.py --variant $v --height 384 --width 512 --frames 3 \
           --threads "$THREADS" --json | tail -1)
    echo "{\"kind\": \"python_reference\", \"result\": $json}" >> "$LINES"
  done
else
  echo "[bench] /usr/bin/python3 has no torch (apt-get install python3-torch): no Python reference" >&2
fi
run default_allocator --variant rayfusion --height 384 --width 512 --frames 3 --allocator default
if [[ $QUICK = 0 ]]; then
  for d in 8 32; do run planes --variant rayfusion --height 384 --width 512 --planes $d --frames 2; done
  for d in 8 16 32; do run attention --attention-memory --planes $d; done
  run attention --attention-memory --height 384 --width 512 --planes 16
  run train_step --train-step --variant rayfusion --height 240 --width 320 --clip 3 --batch 1
  # The same step with one frame's graph alive at a time (src/train/clip_step.h): the 1.5 GiB target.
  run train_step --train-step --variant rayfusion --height 240 --width 320 --clip 3 --batch 1 --recompute frame
  run train_step --train-step --variant rayfusion --height 240 --width 320 --clip 3 --batch 1 --detach-state
fi
TRAIN_SIZES="176x256 384x512"
if [[ $QUICK = 1 ]]; then TRAIN_SIZES="176x256"; fi
for size in $TRAIN_SIZES; do
  h=${size%x*}; w=${size#*x}
  run train_compare --train-step --height "$h" --width "$w" --clip 2 --batch 1 --frames 3
  [[ $BF16 != no ]] && run train_compare --train-step --height "$h" --width "$w" --clip 2 --batch 1 --frames 3 --precision bf16
  run train_compare --train-step --height "$h" --width "$w" --clip 2 --batch 1 --frames 3 --torch-ops
  if /usr/bin/python3 -c "import torch" 2> /dev/null; then
    echo "[bench] python eager reference training step $size" >&2
    json=$(/usr/bin/python3 scripts/reference_model.py --train-step --height "$h" --width "$w" --clip 2 --batch 1 \
           --frames 3 --threads "$THREADS" --json | tail -1)
    echo "{\"kind\": \"python_train\", \"result\": $json}" >> "$LINES"
  fi
done
# 9. `rayfusion train` end to end (loader, losses, AdamW, weight average, log; validation only after the
#    timed steps) over a fixed number of steps, on synthetic rooms rendered at 240x320 and 416x544 for the
#    176x256 and 384x512 crops, 2-frame clips, batch 1: frames/s from log.jsonl between steps 10 and the last.
#    Interleaved with the eager twin's step in rounds (twin, fp32, bf16; RAYFUSION_BENCH_ROUNDS, default 2):
#    this machine's speed drifts by up to 30 % within minutes, and a twin measured minutes apart from the
#    run it is compared with gave ratios that moved as much.
ROUNDS=${RAYFUSION_BENCH_ROUNDS:-2}
E2E_SPECS="176x256:240x320:40 384x512:416x544:16"
if [[ $QUICK = 1 ]]; then E2E_SPECS="176x256:240x320:40"; fi
for spec in $E2E_SPECS; do
  IFS=: read -r crop frame steps <<< "$spec"
  data="$OUT/e2e_data_$frame"
  if [[ ! -f "$data/scannetv2_train.txt" ]]; then
    echo "[bench] rendering synthetic rooms at $frame -> $data" >&2
    "$BIN" generate --config configs/synthetic.yaml --output "$data" synthetic.height="${frame%x*}" \
      synthetic.width="${frame#*x}" synthetic.num_train_sequences=2 synthetic.num_val_sequences=1 \
      synthetic.num_test_sequences=1 synthetic.frames_per_sequence=24 > /dev/null
  fi
  for round in $(seq "$ROUNDS"); do
    if /usr/bin/python3 -c "import torch" 2> /dev/null; then
      echo "[bench] round $round: python eager reference training step $crop" >&2
      json=$(/usr/bin/python3 scripts/reference_model.py --train-step --height "${crop%x*}" --width "${crop#*x}" \
             --clip 2 --batch 1 --frames 3 --threads "$THREADS" --json | tail -1)
      echo "{\"kind\": \"python_train_e2e\", \"round\": $round, \"result\": $json}" >> "$LINES"
    fi
    for precision in fp32 bf16; do
      [[ $precision = bf16 && $BF16 = no ]] && continue
      run_dir="$OUT/e2e_${crop}_$precision"
      rm -rf "$run_dir"
      echo "[bench] round $round: train_e2e $crop crops of $frame frames, $precision, $steps steps" >&2
      "$BIN" train --config configs/synthetic.yaml --output "$run_dir" data.root="$data" \
        data.augment.crop_height="${crop%x*}" data.augment.crop_width="${crop#*x}" data.clip.length=2 \
        data.clip.stride=1 train.batch_size=1 train.max_steps="$steps" train.max_time_s=0 train.log_every_steps=1 \
        train.val_every_steps=0 train.val_max_frames=2 train.checkpoint_every_steps=1000 system.precision="$precision" \
        system.threads="$THREADS" > "$run_dir.log" 2>&1
      python3 - "$run_dir/log.jsonl" "$crop" "$precision" "$round" >> "$LINES" <<'PY'
import json, sys
rec = [r for r in map(json.loads, open(sys.argv[1])) if r.get("type") == "train"]
first = next(r for r in rec if r["step"] >= 10)
last = rec[-1]
h, w = map(int, sys.argv[2].split("x"))
fps = 2 * (last["step"] - first["step"]) / (last["elapsed_s"] - first["elapsed_s"])
print(json.dumps({"kind": "train_e2e", "round": int(sys.argv[4]),
                  "result": {"height_px": h, "width_px": w, "precision": sys.argv[3],
                             "steps": last["step"], "frames_per_s": fps, "ms_per_step": 2000.0 / fps}}))
PY
    done
  done
done
[[ $QUICK = 0 ]] && cost_vs_size
run sgemm --sgemm  # again at the end: the machine's rate may drift during the run
[[ $QUICK = 0 ]] && /usr/bin/python3 scripts/plot_cost_vs_size.py "$LINES" "$OUT/cost_vs_size.png"

python3 - "$LINES" "$OUT/bench.json" <<'PY'
import json, os, platform, sys
lines = [json.loads(l) for l in open(sys.argv[1]) if l.strip()]
by = {}
for l in lines: by.setdefault(l["kind"], []).append(dict(l["result"], **({"round": l["round"]} if "round" in l else {})))
cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), platform.processor())
sgemm = max(r["gflops"] for r in by["sgemm"])
doc = {"machine": {"cpu": cpu, "cores": os.cpu_count(), "threads": by["sgemm"][0]["threads"]},
       "sgemm_gflops": sgemm, "runs": lines}
print(f"\nmachine: {cpu}, {os.cpu_count()} cores, {doc['machine']['threads']} threads; sgemm {sgemm:.1f} GFLOP/s")
print("\n| variant | size | params | ms/frame | peak RSS MiB | stages (ms) |")
print("|---|---|---|---|---|---|")
for r in by.get("inference", []) + by.get("planes", []) + by.get("default_allocator", []):
    stages = ", ".join(f"{k} {v:.0f}" for k, v in r["stage_ms"].items())
    size = f"{r['height_px']}x{r['width_px']}" + (f" D={r['num_planes']}" if r["num_planes"] != 16 else "")
    if r["cpu_allocator"] != "caching": size += " (default allocator)"
    print(f"| {r['variant']} | {size} | {r['parameters']} | {r['median_ms']:.0f} | {r['peak_rss_mib']:.0f} | {stages} |")
pairs = by.get("precision_pair", [])
if pairs:
    print("\n384x512 inference, fp32 and bf16 alternating (ms/frame, peak RSS MiB): " + ", ".join(
        f"{r['precision']} {r['median_ms']:.0f} / {r['peak_rss_mib']:.0f}" for r in pairs))
    doc["inference_384x512_ms"] = {p: [r["median_ms"] for r in pairs if r["precision"] == p] for p in ("fp32", "bf16")}
for p in by.get("profile", []):
    frac = p["achieved_gflops"] / sgemm
    print(f"\nprofile {p['variant']} {p['height_px']}x{p['width_px']}: {p['counted_gflop']:.1f} GFLOP/frame counted, "
          f"{p['median_ms']:.0f} ms/frame -> {p['achieved_gflops']:.1f} GFLOP/s = {100 * frac:.0f} % of sgemm")
    total = sum(p["stage_ms"].values())
    print("  stage shares: " + ", ".join(f"{k} {100 * v / total:.0f} %" for k, v in p["stage_ms"].items()))
    for op in p["top_ops"]:
        print(f"  {op['name']:<36} {op['calls']:>5} calls {op['self_ms']:>8.1f} ms self {op['gflop']:>7.2f} GFLOP")
    doc["profile_fraction_of_sgemm"] = frac
for p in by.get("python_reference", []):
    ours = next((r for r in by.get("profile", []) + by.get("inference", [])
                 if r["variant"] == p["variant"] and r["height_px"] == p["height_px"] and r["width_px"] == p["width_px"]), None)
    line = (f"\npython eager reference {p['variant']} {p['height_px']}x{p['width_px']} (torch {p['torch_version']}): "
            f"{p['median_ms']:.0f} ms/frame, peak RSS {p['peak_rss_mib']:.0f} MiB")
    if ours:
        line += (f"; C++ {ours['median_ms']:.0f} ms/frame, {ours['peak_rss_mib']:.0f} MiB -> "
                 f"{p['median_ms'] / ours['median_ms']:.2f}x faster")
        doc["speedup_vs_python"] = p["median_ms"] / ours["median_ms"]
    print(line)
att = by.get("attention", [])
if att:
    print("\n| grid h x w x D | per-ray scores MiB | per-ray ms (torch / kernel) | whole-volume scores MiB | whole-volume ms |")
    print("|---|---|---|---|---|")
    for a in att:
        wv = f"{a['whole_volume_ms']:.0f}" if a["whole_volume_ran"] else "does not fit"
        print(f"| {a['volume_h']}x{a['volume_w']}x{a['planes']} | {a['per_ray_score_bytes'] / 2**20:.2f} | "
              f"{a['per_ray_ms']:.1f} / {a['per_ray_kernel_ms']:.1f} | {a['whole_volume_score_bytes'] / 2**20:.0f} | {wv} |")
for t in by.get("train_step", []):
    how = ("state detached" if t.get("detach_state") else f"recompute {t.get('recompute', 'none')}")
    print(f"\ntraining step {t['variant']} {t['height_px']}x{t['width_px']}, clip {t['clip_length']} x batch "
          f"{t['batch_size']}, {how}: {t['median_ms']:.0f} ms/step, peak RSS {t['peak_rss_mib']:.0f} MiB")
compare = by.get("train_compare", [])
if compare:
    print("\n| training step (2-frame clip, batch 1) | crop | ms/step | frames/s | vs eager PyTorch | peak RSS MiB |")
    print("|---|---|---|---|---|---|")
    for size in sorted({(t["height_px"], t["width_px"]) for t in compare}):
        py = next((p for p in by.get("python_train", []) if (p["height_px"], p["width_px"]) == size), None)
        rows = [(("rayfusion " + t["precision"]) if t["cpu_training_kernels"] else "rayfusion fp32, LibTorch ops only", t)
                for t in compare if (t["height_px"], t["width_px"]) == size]
        if py: rows.append(("eager PyTorch twin fp32", py))
        for name, t in rows:
            fps = 1000.0 * t["clip_length"] * t["batch_size"] / t["median_ms"]
            vs = f"{py['median_ms'] / t['median_ms']:.2f}x" if py else "-"
            print(f"| {name} | {size[0]}x{size[1]} | {t['median_ms']:.0f} | {fps:.2f} | {vs} | {t['peak_rss_mib']:.0f} |")
            doc.setdefault("training_vs_eager", {})[f"{name} {size[0]}x{size[1]}"] = \
                (py["median_ms"] / t["median_ms"]) if py else None
e2e = by.get("train_e2e", [])
if e2e:
    print("\n| `rayfusion train` end to end (2-frame clips, batch 1) | crop | ms/step | frames/s | the eager twin's step, "
          "ms (same round) | vs the twin, per round | vs the twin, means |")
    print("|---|---|---|---|---|---|---|")
    mean = lambda xs: sum(xs) / len(xs)
    for key in sorted({(t["precision"], t["height_px"], t["width_px"]) for t in e2e}, key=lambda k: (k[1], k[0])):
        runs = sorted((t for t in e2e if (t["precision"], t["height_px"], t["width_px"]) == key), key=lambda t: t["round"])
        twins = {p["round"]: p["median_ms"] for p in by.get("python_train_e2e", [])
                 if (p["height_px"], p["width_px"]) == key[1:]}
        ours = [t["ms_per_step"] for t in runs]
        paired = [(twins[t["round"]], t["ms_per_step"]) for t in runs if t["round"] in twins]
        per_round = ", ".join(f"{a / b:.2f}x" for a, b in paired) or "-"
        means = mean([a for a, _ in paired]) / mean([b for _, b in paired]) if paired else None
        print(f"| rayfusion train {key[0]} | {key[1]}x{key[2]} | {', '.join(f'{x:.0f}' for x in ours)} | "
              f"{', '.join(f'{2000.0 / x:.2f}' for x in ours)} | {', '.join(f'{a:.0f}' for a, _ in paired) or '-'} | "
              f"{per_round} | {f'{means:.2f}x' if means else '-'} |")
        doc.setdefault("train_e2e_vs_eager_step", {})[f"{key[0]} {key[1]}x{key[2]}"] = means
tmp = sys.argv[2] + ".tmp"
with open(tmp, "w") as f: json.dump(doc, f, indent=1)
os.replace(tmp, sys.argv[2])
print(f"\nwrote {sys.argv[2]}")
PY
rm -f "$LINES"
