#!/usr/bin/env bash
# The installed package as a user meets it: `cmake --install` to a temporary prefix, examples/cpp configured
# and built against that prefix only, then examples/cpp (the checkpoint) and examples/python (its export)
# run on the fixture's recording; both must give `rayfusion infer --npy`'s depths: the C++ API exactly
# (the same library code, bit for bit), the Python export within 1e-4 m (a traced graph, fp32).
#   tests/api/examples_test.sh BUILD/rayfusion BUILD_DIR FIXTURE_DIR
set -euo pipefail
bin=$1
build=$2
fixture=$3
src=$(cd "$(dirname "$0")/../.." && pwd)
python=${RAYFUSION_PYTHON:-/usr/bin/python3}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
ckpt=$fixture/run/checkpoints/last.pt
rec=$fixture/recording

cmake --install "$build" --prefix "$tmp/prefix" > "$tmp/install.log"
for f in lib/librayfusion.so include/rayfusion/depth_completer.h include/rayfusion/error.h bin/rayfusion \
         share/rayfusion/configs/base.yaml lib/cmake/RayFusion/RayFusionConfig.cmake lib/pkgconfig/rayfusion.pc; do
  [ -e "$tmp/prefix/$f" ] || { echo "FAIL: the install has no $f"; exit 1; }
done
# Nothing internal is installed or exported: no static layer library; the interface a consumer compiles and
# links with (INTERFACE_*) names OpenCV only. (IMPORTED_LINK_DEPENDENT_LIBRARIES lists the private shared
# libraries for the linker's -rpath-link only.)
if find "$tmp/prefix" -name 'librayfusion_*.a' | grep -q .; then echo "FAIL: a static layer library was installed"; exit 1; fi
if grep 'INTERFACE_' "$tmp/prefix"/lib/cmake/RayFusion/RayFusionTargets*.cmake | grep -i 'torch\|yaml\|spdlog\|fmt\|rayfusion_'; then
  echo "FAIL: a private dependency is in the exported interface"; exit 1
fi
# pkg-config resolves the installed paths (relative to the .pc file).
pc() { PKG_CONFIG_PATH=$tmp/prefix/lib/pkgconfig pkg-config "$@" rayfusion; }
[ "$(realpath "$(pc --variable=includedir)")" = "$(realpath "$tmp/prefix/include")" ] \
  && [[ "$(pc --libs)" == *-lrayfusion* ]] && [[ "$(pc --cflags)" == *opencv4* ]] \
  || { echo "FAIL: pkg-config rayfusion: $(pc --cflags --libs)"; exit 1; }

# The example against the prefix only: a fresh CMake project that knows nothing of the source tree.
cmake -S "$src/examples/cpp" -B "$tmp/example" -G Ninja -DCMAKE_BUILD_TYPE=Release \
  -DCMAKE_PREFIX_PATH="$tmp/prefix" -DCMAKE_EXPORT_COMPILE_COMMANDS=ON > "$tmp/configure.log"
cmake --build "$tmp/example" > "$tmp/build.log"
if grep -q -- "-I$src\|-isystem $src\|$build" "$tmp/example/compile_commands.json"; then
  echo "FAIL: the example compiled with a path into the source or build tree"; exit 1
fi

"$tmp/example/rayfusion_stream" "$ckpt" "$rec" "$tmp/cpp" fp32 2 | tee "$tmp/cpp.log"
grep -q "^1: 48x32, fused, .* ms, MAE .* mm$" "$tmp/cpp.log" || { echo "FAIL: no fused frame 1 with its MAE"; exit 1; }
"$python" "$src/examples/python/stream_folder.py" "$fixture/export.pt" "$rec" "$tmp/py"
"$bin" infer --checkpoint "$ckpt" --input "$rec" --output "$tmp/infer" --npy system.precision=fp32 system.threads=2 \
  system.log_level=warn > /dev/null

"$python" - "$tmp" <<'PY'
import pathlib, sys
import numpy as np
tmp = pathlib.Path(sys.argv[1])
stems = sorted(p.stem for p in (tmp / "infer" / "npy").glob("*.npy"))
assert len(stems) == 4, stems
for stem in stems:
    ref = np.load(tmp / "infer" / "npy" / f"{stem}.npy")
    cpp = np.load(tmp / "cpp" / f"{stem}.npy")
    py = np.load(tmp / "py" / f"{stem}.npy")
    assert ref.shape == cpp.shape == py.shape == (32, 48), (stem, ref.shape, cpp.shape, py.shape)
    d_cpp, d_py = np.abs(cpp - ref).max(), np.abs(py - ref).max()
    print(f"frame {stem}: max |C++ - infer| = {d_cpp:.3g} m, max |Python - infer| = {d_py:.3g} m")
    assert d_cpp == 0.0, f"frame {stem}: the C++ API differs from infer by {d_cpp} m"
    assert d_py <= 1e-4, f"frame {stem}: the Python export differs from infer by {d_py} m"
print("OK: examples match rayfusion infer")
PY
