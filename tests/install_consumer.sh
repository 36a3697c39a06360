#!/usr/bin/env bash
# The installed package: `cmake --install` into a scratch prefix, then a consumer project outside
# the tree (tests/consumer) configured with find_package(Pro3D) against that prefix, built, and run
# on a tiny exported BEVHeight model: its labels must equal `pro3d detect`'s for the same frame
# (the consumer hands the pixels in as RGB, the CLI as BGR), and a bad weights path exits 2.
set -euo pipefail
SRC=${P3D_SOURCE_DIR:?}
BIN=${P3D_BINARY_DIR:?}
CLI=${P3D_CLI:?}
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
cmake --install "$BIN" --prefix "$T/prefix" >/dev/null
test -f "$T/prefix/include/pro3d/api/pro3d.h" && test -f "$T/prefix/lib/libpro3d.a"
test -f "$T/prefix/lib/cmake/Pro3D/Pro3DConfig.cmake" && test -f "$T/prefix/lib/cmake/Pro3D/Pro3DConfigVersion.cmake"
cmake -S "$SRC/tests/consumer" -B "$T/build" -DCMAKE_BUILD_TYPE=Release -DCMAKE_PREFIX_PATH="$T/prefix" >/dev/null
cmake --build "$T/build" -j2 >/dev/null
PYTHONPATH="$SRC/reference" /usr/bin/python3 "$SRC/tests/bevgeom/make_detect_case.py" "$T/case" >/dev/null
/usr/bin/python3 - "$T/case/000042.png" "$T/frame.ppm" <<'PY'
import sys
from PIL import Image
im = Image.open(sys.argv[1]).convert("RGB")
with open(sys.argv[2], "wb") as f:
    f.write(b"P6\n%d %d\n255\n" % im.size + im.tobytes())
PY
"$T/build/consumer" "$T/case/tiny.safetensors" "$T/frame.ppm" "$T/case/intr.json,$T/case/l2c.json" > "$T/consumer.txt"
"$CLI" detect --weights "$T/case/tiny.safetensors" --image "$T/case/000042.png" \
    --calib "$T/case/intr.json,$T/case/l2c.json" --out "$T/out" --threads 2 >/dev/null
[ -s "$T/consumer.txt" ] || { echo "consumer printed no boxes"; exit 1; }
cmp "$T/consumer.txt" "$T/out/000042.txt"
set +e
"$T/build/consumer" "$T/missing.safetensors" "$T/frame.ppm" "$T/case/intr.json" 2> "$T/err.txt"
rc=$?
set -e
[ $rc = 2 ] && grep -q "missing.safetensors" "$T/err.txt" && [ "$(wc -l < "$T/err.txt")" = 1 ]
echo "install_consumer: installed package builds a consumer; its labels equal pro3d detect's"
