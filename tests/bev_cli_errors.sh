#!/usr/bin/env bash
# pro3d detect / draw on bad input: exit status 2 and exactly one line on stderr naming the problem.
set -uo pipefail
CLI=${P3D_CLI:?}
SRC=${P3D_SOURCE_DIR:-.}
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
fail=0
C="$SRC/tests/data/calib"
DAIR="$C/dair_intrinsic.json,$C/dair_l2c.json"
# expect STATUS PATTERN -- command...
expect() {
    local want=$1 pat=$2
    shift 3
    "$@" >"$T/out.txt" 2>"$T/err.txt"
    local rc=$?
    local lines
    lines=$(wc -l <"$T/err.txt")
    if [ "$rc" != "$want" ] || [ "$lines" != 1 ] || ! grep -q -- "$pat" "$T/err.txt"; then
        echo "FAIL (rc $rc, $lines stderr lines, want $want /$pat/): $*"
        cat "$T/err.txt"
        fail=1
    fi
}
PYTHONPATH="$SRC/reference" /usr/bin/python3 "$SRC/tests/bevgeom/make_detect_case.py" "$T/case" >/dev/null
W="$T/case/tiny.safetensors"
IMG="$T/case/000042.png"
CAL="$T/case/intr.json,$T/case/l2c.json"
printf 'not an image' >"$T/bad.png"
printf '{"cam_K": [1, 2, 3]}' >"$T/k3.json"
printf 'x y z w\n' >"$T/badlist.txt"
printf 'Car 0 0 0 1 2 3 4 1.5 1.8\n' >"$T/badlabel.txt"
printf 'junk' >"$T/bad.safetensors"
cp "$SRC/tests/data/calib/dair_intrinsic.json" "$T/big.json"

# detect
expect 2 "weights" -- "$CLI" detect --image "$IMG" --calib "$CAL" --out "$T/o"
expect 2 "nope.safetensors" -- "$CLI" detect --weights "$T/nope.safetensors" --image "$IMG" --calib "$CAL" --out "$T/o"
expect 2 "bad.safetensors" -- "$CLI" detect --weights "$T/bad.safetensors" --image "$IMG" --calib "$CAL" --out "$T/o"
expect 2 "missing.png: image file not found" -- "$CLI" detect --weights "$W" --image "$T/missing.png" --calib "$CAL" --out "$T/o"
expect 2 "bad.png: cannot decode image" -- "$CLI" detect --weights "$W" --image "$T/bad.png" --calib "$CAL" --out "$T/o"
/usr/bin/python3 -c "import cv2, numpy as np; cv2.imwrite('$T/wrong.png', np.zeros((50, 70, 3), np.uint8))"
expect 2 "is 70x50 but the model config expects 160x80" -- "$CLI" detect --weights "$W" --image "$T/wrong.png" --calib "$CAL" --out "$T/o"
expect 2 "k3.json: 'cam_K' must be 3x3" -- "$CLI" detect --weights "$W" --image "$IMG" --calib "$T/k3.json,$T/case/l2c.json" --out "$T/o"
expect 2 "virtuallidar_to_camera" -- "$CLI" detect --weights "$W" --image "$IMG" --calib "$T/big.json" --out "$T/o"
expect 2 "unknown calibration format 'nusc'" -- "$CLI" detect --weights "$W" --image "$IMG" --calib "$CAL" --format nusc --out "$T/o"
expect 2 "badlist.txt:1: expected 'IMAGE CALIB" -- "$CLI" detect --weights "$W" --list "$T/badlist.txt" --out "$T/o"
expect 2 "either --list or --image" -- "$CLI" detect --weights "$W" --list "$T/badlist.txt" --image "$IMG" --out "$T/o"
expect 2 "are required" -- "$CLI" detect --weights "$W" --image "$IMG" --out "$T/o"
expect 2 "threads" -- "$CLI" detect --weights "$W" --image "$IMG" --calib "$CAL" --out "$T/o" --threads 0
expect 2 "bogus" -- "$CLI" detect --weights "$W" --image "$IMG" --calib "$CAL" --out "$T/o" --bogus
# limits (docs/reliability.md "Limits"): image size from the header, text file size, list frames
/usr/bin/python3 - "$T" <<'PY'
import struct, sys, zlib
t = sys.argv[1]
def png(w, h):
    ihdr = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + struct.pack(">I", 13) + b"IHDR" + ihdr + struct.pack(">I", zlib.crc32(b"IHDR" + ihdr))
open(t + "/huge.png", "wb").write(png(20000, 20000))
open(t + "/wide.png", "wb").write(png(16385, 1))
with open(t + "/many.txt", "w") as f:
    f.write("a.png b.json\n" * 100001)
PY
expect 2 "huge.png: PNG image of 20000x20000 pixels exceeds the limit" -- "$CLI" detect --weights "$W" --image "$T/huge.png" --calib "$CAL" --out "$T/o"
expect 2 "wide.png: PNG image of 16385x1 pixels exceeds the limit of 16384 pixels a side" -- "$CLI" draw --image "$T/wide.png" --calib "$CAL" --labels "$T/case/expected.txt" --out "$T/x.png"
expect 2 "many.txt:100001: more than the limit of 100000 frames" -- "$CLI" detect --weights "$W" --list "$T/many.txt" --out "$T/o"
head -c $((16 * 1024 * 1024 + 1)) /dev/zero | tr '\0' ' ' >"$T/bigcal.json"
expect 2 "bigcal.json: file is 16777217 bytes, more than the limit of 16777216 bytes" -- "$CLI" detect --weights "$W" --image "$IMG" --calib "$T/bigcal.json,$T/case/l2c.json" --out "$T/o"
printf '{"cam_K": [1e600, 0, 1, 0, 1, 1, 0, 0, 1]}' >"$T/k600.json"
expect 2 "k600.json: invalid JSON" -- "$CLI" detect --weights "$W" --image "$IMG" --calib "$T/k600.json,$T/case/l2c.json" --out "$T/o"
# the scene prior (BEVHeight w/ scene prior, config use_prior): missing for a use_prior model,
# given to one without, a size other than the frame's, the night prior without the day prior
WP="$T/case/tiny_prior.safetensors"
expect 2 "000042.png: this model was trained with a scene prior" -- "$CLI" detect --weights "$WP" --image "$IMG" --calib "$CAL" --out "$T/o"
expect 2 "000042.png: this model takes no scene prior" -- "$CLI" detect --weights "$W" --image "$IMG" --calib "$CAL" \
    --prior "$T/case/prior_day.png" --out "$T/o"
expect 2 "000042.png: this model was trained with a scene prior" -- "$CLI" detect --weights "$WP" --list "$T/case/list.txt" --out "$T/o"
expect 2 "wrong.png: scene prior is 70x50, the frame (.*000042.png) 160x80" -- "$CLI" detect --weights "$WP" --image "$IMG" \
    --calib "$CAL" --prior "$T/wrong.png" --out "$T/o"
expect 2 "prior-night needs --prior" -- "$CLI" detect --weights "$WP" --image "$IMG" --calib "$CAL" \
    --prior-night "$T/case/prior_night.png" --out "$T/o"
# draw
expect 2 "bad.png: cannot decode image" -- "$CLI" draw --image "$T/bad.png" --calib "$DAIR" --labels "$T/badlabel.txt" --out "$T/x.png"
expect 2 "k3.json" -- "$CLI" draw --image "$IMG" --calib "$T/k3.json,$C/dair_l2c.json" --labels "$T/badlabel.txt" --out "$T/x.png"
expect 2 "badlabel.txt:1" -- "$CLI" draw --image "$IMG" --calib "$CAL" --labels "$T/badlabel.txt" --out "$T/x.png"
expect 2 "cannot write image" -- "$CLI" draw --image "$IMG" --calib "$CAL" --labels "$T/case/expected.txt" --out "$T/no/such/dir/x.png"
expect 2 "bev-range" -- "$CLI" draw --image "$IMG" --calib "$CAL" --labels "$T/case/expected.txt" --bev-range 5 1 0 1 --out "$T/x.png"
expect 2 "labels" -- "$CLI" draw --image "$IMG" --calib "$CAL" --out "$T/x.png"
[ "$fail" = 0 ] && echo "bev_cli_errors: OK"
exit $fail
