#!/usr/bin/env bash
# scripts/error_by_sample_distance.py on fabricated eval folders whose errors are known per distance bin,
# and its refusals (another sparse input, no images folder, bad bins).
set -euo pipefail
HERE=$(cd "$(dirname "$0")/../.." && pwd)
SCRIPT="$HERE/scripts/error_by_sample_distance.py"
PY=/usr/bin/python3
$PY -c "import numpy, cv2" 2>/dev/null || { echo "error_by_sample_distance_test: /usr/bin/python3 lacks numpy or cv2 (python3-opencv): skipped"; exit 0; }
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT
fail() { echo "error_by_sample_distance_test: FAIL: $*" >&2; exit 1; }

# One 20x20 frame, ground truth 2 m, one sample at (0, 0). "a" is 10 mm too far everywhere; "b" is exact
# within 10 px of the sample and 20 mm too near beyond.
$PY - "$TMP" <<'EOF2'
import numpy as np, os, sys
root = sys.argv[1]
gt = np.full((20, 20), 2.0, np.float32)
sparse = np.zeros((20, 20), np.float32); sparse[0, 0] = 2.0
yy, xx = np.mgrid[0:20, 0:20]
far = np.hypot(yy, xx) >= 10
for name, depth in (("a", gt + 0.01), ("b", np.where(far, gt - 0.02, gt)), ("c", gt)):
    d = os.path.join(root, name, "images"); os.makedirs(d)
    np.save(os.path.join(d, "f0_gt.npy"), gt)
    np.save(os.path.join(d, "f0_depth.npy"), depth.astype(np.float32))
    s = sparse.copy()
    if name == "c":
        s[5, 5] = 2.0  # another sparse input
    np.save(os.path.join(d, "f0_sparse.npy"), s)
EOF2
out=$($PY "$SCRIPT" "$TMP/a" "$TMP/b" --bins 0,10 --json "$TMP/r.json")
echo "$out"
$PY - "$TMP/r.json" <<'EOF2' || fail "figures"
import json, sys
r = json.load(open(sys.argv[1]))
near, far = r["bins"]
a, b = sys.argv[1].replace("r.json", "a"), sys.argv[1].replace("r.json", "b")
assert r["frames"] == 1
assert near["pixels"] + far["pixels"] == 400, (near, far)
for row in (near, far):
    assert abs(row[a]["mae_mm"] - 10) < 1e-3 and abs(row[a]["bias_mm"] - 10) < 1e-3, row
assert abs(near[b]["mae_mm"]) < 1e-3 and abs(far[b]["mae_mm"] - 20) < 1e-3 and abs(far[b]["bias_mm"] + 20) < 1e-3
assert abs(r["all"][b]["mae_mm"] - 20 * far["pixels"] / 400) < 1e-3
EOF2
echo "$out" | grep -q "| 0-10 |" || fail "no 0-10 px row"
echo "$out" | grep -q "| >= 10 |" || fail "no open last row"

expect_error() {  # expect_error WORDS_IN_MESSAGE ARGS...
  local want=$1; shift
  local msg rc=0
  msg=$($PY "$SCRIPT" "$@" 2>&1) || rc=$?
  [ "$rc" = 1 ] || fail "expected exit 1 (got $rc) from: $*"
  echo "$msg" | grep -qF -- "$want" || fail "message lacks '$want': $msg"
}
expect_error "another sparse input" "$TMP/a" "$TMP/c"
expect_error "no images folder" "$TMP/a" "$TMP/missing"
expect_error "increasing edges" "$TMP/a" --bins 5,1
echo "error_by_sample_distance_test: all checks passed"
