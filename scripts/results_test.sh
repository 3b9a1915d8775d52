#!/usr/bin/env bash
# Test of scripts/results.sh on a throw-away copy (--root): collects two fabricated metrics.json (one in m and
# 1/m, one in mm and 1/km) and a fabricated bench.json, renders, and checks that the tables hold their values
# in mm and 1/km, that the README's text outside the results block is kept, that rendering twice gives the same
# bytes, that collecting a NAME again replaces its row in place, and that bad input is refused.
#   scripts/results_test.sh        (exit 0: passed; it prints what failed otherwise)
set -euo pipefail
HERE="$(cd "$(dirname "$0")" && pwd)"
RESULTS="$HERE/results.sh"
TMP=$(mktemp -d)
trap '[ -n "${KEEP:-}" ] || rm -rf "$TMP"' EXIT
ROOT="$TMP/repo"
mkdir -p "$ROOT/docs" "$TMP/eval_m" "$TMP/eval_mm" "$TMP/eval_nounits"

fail() { echo "results_test: FAIL: $*" >&2; exit 1; }
has() { grep -qF -- "$2" "$1" || fail "$1 lacks: $2"; }
lacks() { if grep -qF -- "$2" "$1"; then fail "$1 should not hold: $2"; fi; }

cat > "$ROOT/README.md" <<'EOF'
# A project

Text before the block.

<!-- results:begin -->
stale text that render replaces
<!-- results:end -->

Text after the block.
EOF

# A walk-like run in metres: MAE 0.0251 m = 25.1 mm, RMSE 0.0669 m = 66.9 mm, iMAE 0.0082 1/m = 8.20 1/km.
cat > "$TMP/eval_m/metrics.json" <<'EOF'
{"method": "rayfusion", "mae": 0.0251, "rmse": 0.0669, "imae": 0.0082, "irmse": 0.0195, "rel": 0.0137,
 "delta1": 0.995, "delta2": 0.9985, "delta3": 0.9994, "frames": 50, "time_per_frame_s": 0.071,
 "peak_rss_mib": 305.2, "units": {"mae": "m", "rmse": "m", "imae": "1/m", "irmse": "1/m"},
 "distance_bands": [{"range_m": [0.0, 1.5], "mae": 0.0259, "rmse": 0.0708, "imae": 0.0161, "irmse": 0.03,
                     "rel": 0.02, "delta1": 0.99, "frames": 32, "valid_pixels": 1234}]}
EOF
# A KITTI-like run in mm: MAE 484.9 mm, iMAE 5.30 1/km.
cat > "$TMP/eval_mm/metrics.json" <<'EOF'
{"method": "nearest", "mae": 484.886, "rmse": 2238.34, "imae": 5.297, "irmse": 16.797, "rel": 0.048,
 "delta1": 0.97, "delta2": 0.98, "delta3": 0.99, "frames": 20,
 "units": {"mae": "mm", "rmse": "mm", "imae": "1/km", "irmse": "1/km"},
 "distance_bands": [{"range_m": [20.0, 40.0], "mae": 877.03, "rmse": 2926.2, "imae": 1.27, "irmse": 5.28,
                     "rel": 0.03, "delta1": 0.97, "frames": 20, "valid_pixels": 107474}]}
EOF
echo '{"mae": 1, "rmse": 1, "imae": 1, "irmse": 1, "frames": 1}' > "$TMP/eval_nounits/metrics.json"
# A bench.json as scripts/bench.sh writes it, reduced to what the speed table reads.
cat > "$TMP/bench.json" <<'EOF'
{"machine": {"cpu": "Test CPU", "cores": 2, "threads": 2}, "sgemm_gflops": 201.0,
 "runs": [{"kind": "precision_pair", "result": {"variant": "rayfusion", "height_px": 384, "width_px": 512,
           "num_planes": 16, "cpu_allocator": "caching", "precision": "fp32", "median_ms": 431.0, "peak_rss_mib": 449.0}},
          {"kind": "precision_pair", "result": {"variant": "rayfusion", "height_px": 384, "width_px": 512,
           "num_planes": 16, "cpu_allocator": "caching", "precision": "bf16", "median_ms": 257.0, "peak_rss_mib": 388.0}},
          {"kind": "python_reference", "result": {"variant": "rayfusion", "height_px": 384, "width_px": 512,
           "median_ms": 3741.0, "peak_rss_mib": 978.0}},
          {"kind": "train_e2e", "round": 1, "result": {"height_px": 176, "width_px": 256, "precision": "fp32",
           "steps": 40, "frames_per_s": 2.7, "ms_per_step": 741.0}}],
 "train_e2e_vs_eager_step": {"fp32 176x256": 4.06}}
EOF
touch -d "2020-01-02 12:00:00 UTC" "$TMP/eval_m/metrics.json"

"$RESULTS" collect walk_a "$TMP/eval_m" --root "$ROOT" --table walk --row "fused, fabricated" \
  --command "rayfusion eval --output eval_m" --train-command "rayfusion train --output run" --commit abc1234
"$RESULTS" collect kitti_b "$TMP/eval_mm" --root "$ROOT" --table kitti --row "nearest, fabricated" \
  --command "rayfusion eval --output eval_mm" --commit def5678 --date 2021-03-04
"$RESULTS" collect speed_c "$TMP/bench.json" --root "$ROOT" --table speed --row "bench, fabricated" \
  --command "scripts/bench.sh" --commit 0123abc --date 2022-05-06

RUNS="$ROOT/docs/results/runs"
for f in walk_a kitti_b speed_c; do [ -f "$RUNS/$f.json" ] || fail "collect wrote no runs/$f.json"; done
for f in "$RUNS"/.* "$RUNS"/*; do case "$f" in *.tmp) fail "a temporary file was left: $f" ;; esac; done
/usr/bin/python3 - "$RUNS" <<'EOF' || fail "collected fields"
import json, sys
a = json.load(open(sys.argv[1] + "/walk_a.json"))
b = json.load(open(sys.argv[1] + "/kitti_b.json"))
assert a["date"] == "2020-01-02", a["date"]          # the metrics.json's mtime
assert a["commit"] == "abc1234" and a["table"] == "walk" and a["row"] == "fused, fabricated", a
assert a["command"] == "rayfusion eval --output eval_m" and a["train_command"] == "rayfusion train --output run"
assert a["mae"] == 0.0251 and a["units"]["mae"] == "m"  # the JSON is copied as it was
assert b["date"] == "2021-03-04" and b["seq"] == a["seq"] + 1, (b["date"], a["seq"], b["seq"])
EOF

"$RESULTS" render --root "$ROOT"
MD="$ROOT/docs/results.md"
RD="$ROOT/README.md"
# Metres converted to mm and 1/km, mm kept, in both files.
for f in "$MD" "$RD"; do
  has "$f" "| fused, fabricated | 25.1 | 66.9 | 8.20 | 19.50 |"
  has "$f" "| nearest, fabricated | 484.9 | 2238.3 | 5.30 | 16.80 |"
  has "$f" "2020-01-02 | abc1234 |"
  has "$f" "2021-03-04 | def5678 |"
  has "$f" "1. \`rayfusion eval --output eval_m\`"
  has "$f" "Row 1: the model was trained by \`rayfusion train --output run\`."
done
has "$MD" "| fused, fabricated [1] | 0-1.5 m | 25.9 | 70.8 | 16.10 | 30.00 |"   # a band, m -> mm
has "$MD" "| nearest, fabricated [1] | 20-40 m | 877.0 | 2926.2 | 1.27 | 5.28 |"
has "$MD" "| 0.0137 | 0.9950 | 0.9985 | 0.9994 | 50 | 0.071 | 305 |"           # the other columns
has "$MD" "| 431 | 257 | 449 / 388 |"                                            # the speed table
has "$RD" "| bench, fabricated | 201 | 431 | 257 | 3741 | 741 (4.06x) | 2022-05-06 | 0123abc | [1] |"
has "$MD" "Synthetic demo"                                                       # listed as not collected
has "$RD" "Text before the block."
has "$RD" "Text after the block."
lacks "$RD" "stale text that render replaces"
if [ "$(grep -c 'results:begin' "$RD")" != 1 ] || [ "$(grep -c 'results:end' "$RD")" != 1 ]; then fail "markers"; fi

# Rendering twice gives the same bytes.
cp "$MD" "$TMP/md1"; cp "$RD" "$TMP/rd1"
"$RESULTS" render --root "$ROOT" > /dev/null
cmp -s "$MD" "$TMP/md1" || fail "docs/results.md differs between two renders"
cmp -s "$RD" "$TMP/rd1" || fail "README.md differs between two renders"

# Collecting a NAME again replaces its row and keeps its place (walk_a before a newer walk row).
"$RESULTS" collect walk_z "$TMP/eval_mm" --root "$ROOT" --table walk --row "a later row" --command "c" --commit 1 > /dev/null
sed -i 's/"mae": 0.0251/"mae": 0.0301/' "$TMP/eval_m/metrics.json"
"$RESULTS" collect walk_a "$TMP/eval_m" --root "$ROOT" --table walk --row "fused, again" --command "c2" --commit 2 > /dev/null
"$RESULTS" render --root "$ROOT" > /dev/null
has "$MD" "| fused, again | 30.1 |"
lacks "$MD" "fused, fabricated"
first=$(grep -n "fused, again |" "$MD" | head -1 | cut -d: -f1)
later=$(grep -n "a later row |" "$MD" | head -1 | cut -d: -f1)
[ "$first" -lt "$later" ] || fail "a replaced row moved after a newer one"

# --no-bands leaves the bands out.
"$RESULTS" collect kitti_b "$TMP/eval_mm" --root "$ROOT" --table kitti --row "nearest, no bands" --command "c" \
  --commit 3 --no-bands > /dev/null
"$RESULTS" render --root "$ROOT" > /dev/null
lacks "$MD" "nearest, no bands [1] | 20-40 m"

# The commit defaults to HEAD of --root.
git -C "$ROOT" init -q
git -C "$ROOT" -c user.name=t -c user.email=t@example.invalid commit -q --allow-empty -m t
"$RESULTS" collect walk_h "$TMP/eval_mm" --root "$ROOT" --table walk --row "h" --command "c" > /dev/null
want=$(git -C "$ROOT" rev-parse --short HEAD)
/usr/bin/python3 -c "import json, sys; assert json.load(open(sys.argv[1]))['commit'] == sys.argv[2]" \
  "$RUNS/walk_h.json" "$want" || fail "default commit is not HEAD"

# The same methods at several densities: in the README a method a line and a density a column (MAE and
# iMAE), each other column's command as what it adds to the first column's.
"$RESULTS" collect demo_a "$TMP/eval_m" --root "$ROOT" --table demo --row "fused, 300 points" \
  --command "rayfusion eval --output e300 --save-images 4" --train-command "rayfusion train" --commit 5 > /dev/null
"$RESULTS" collect demo_b "$TMP/eval_mm" --root "$ROOT" --table demo --row "fused, 30 points" \
  --command "rayfusion eval --output e30 n=30" --train-command "rayfusion train" --commit 5 > /dev/null
"$RESULTS" collect demo_c "$TMP/eval_m" --root "$ROOT" --table demo --row "nearest, 300 points" \
  --command "rayfusion eval --baseline nearest" --commit 5 > /dev/null
"$RESULTS" render --root "$ROOT" > /dev/null
has "$RD" "|  | 300 points: MAE m (iMAE 1/m) | 30 points: MAE m (iMAE 1/m) | date | commit | cmd |"
has "$RD" "| fused | 0.0301 (0.0082) | 0.4849 (0.0053) | "
has "$RD" "| nearest | 0.0301 (0.0082) | - | "
has "$RD" "1. \`rayfusion eval --output e300 --save-images 4\`; 30 points: + \`n=30\` into \`e30\`"
has "$RD" "Row 1: the model was trained by \`rayfusion train\`."
has "$MD" "| fused, 30 points | 0.4849 |"   # results.md keeps a run a row

# scripts/bench.sh --sizes' lines: every size a row, and the log-log exponent (time doubling with the pixels: 1.00).
printf '%s\n' '{"kind": "sgemm", "result": {"gflops": 200}}' \
  '{"kind": "size_inference", "result": {"height_px": 100, "width_px": 100, "num_planes": 16, "median_ms": 10, "peak_rss_mib": 100}}' \
  '{"kind": "size_inference", "result": {"height_px": 200, "width_px": 200, "num_planes": 16, "median_ms": 40, "peak_rss_mib": 100}}' \
  > "$TMP/sizes.jsonl"
"$RESULTS" collect sizes_a "$TMP/sizes.jsonl" --root "$ROOT" --table cost_vs_size --row r --command "scripts/bench.sh --sizes" \
  --commit 6 > /dev/null
"$RESULTS" render --root "$ROOT" > /dev/null
has "$MD" "| inference, per frame | 200x200 | 16 | 40 | 1.00 | 62.5 | 100 |"
has "$MD" "| inference, per frame | 16 | 1.00 | 0.00 | [1] |"
echo '{"kind": "size_train", "result": {"height_px": 1}}' > "$TMP/bad.jsonl"

# Bad input is refused with exit 1 and nothing written.
expect_error() {
  local out rc=0
  out=$("$@" 2>&1) || rc=$?
  [ "$rc" = 1 ] || fail "expected exit 1 (got $rc) from: $* ($out)"
}
expect_error "$RESULTS" collect x "$TMP/eval_nounits" --root "$ROOT" --table walk --row r --command c --commit 1
expect_error "$RESULTS" collect x "$TMP/eval_m" --root "$ROOT" --table no_such_table --row r --command c --commit 1
expect_error "$RESULTS" collect x "$TMP/eval_m" --root "$ROOT" --table speed --row r --command c --commit 1
expect_error "$RESULTS" collect x "$TMP/missing" --root "$ROOT" --table walk --row r --command c --commit 1
expect_error "$RESULTS" collect x "$TMP/bad.jsonl" --root "$ROOT" --table cost_vs_size --row r --command c --commit 1
expect_error "$RESULTS" collect "../x" "$TMP/eval_m" --root "$ROOT" --table walk --row r --command c --commit 1
[ ! -e "$RUNS/x.json" ] || fail "a refused collect wrote runs/x.json"
printf '# no markers\n' > "$TMP/README.nomarkers"
cp "$TMP/README.nomarkers" "$RD"
expect_error "$RESULTS" render --root "$ROOT"

echo "results_test: all checks passed"
