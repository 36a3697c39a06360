#!/usr/bin/env bash
# pro3d synth end to end: same seed -> same bytes (any thread count), other seed -> different,
# the DAIR/KITTI layout is complete, GT evaluated against itself scores every box, bad flags exit 2.
set -u
CLI=${P3D_CLI:?P3D_CLI not set}
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
fails=0
fail() { echo "FAIL: $*"; fails=$((fails + 1)); }

"$CLI" synth --out "$T/a" --cameras 2 --frames 5 --seed 42 --size 320x180 --night 0.4 --threads 1 -q >/dev/null || fail "synth a"
"$CLI" synth --out "$T/b" --cameras 2 --frames 5 --seed 42 --size 320x180 --night 0.4 --threads 2 2>"$T/progress" >/dev/null || fail "synth b"
"$CLI" synth --out "$T/c" --cameras 2 --frames 5 --seed 43 --size 320x180 --night 0.4 -q >/dev/null || fail "synth c"
diff -r "$T/a" "$T/b" >/dev/null || fail "same seed, different bytes"
cmp -s "$T/a/image/000000.jpg" "$T/c/image/000000.jpg" && fail "different seed, same image"
grep -q '5/5 frames' "$T/progress" || fail "no progress bar on stderr"
for f in image/000004.jpg calib/camera_intrinsic/000004.json calib/virtuallidar_to_camera/000004.json \
         label/camera/000004.json label/virtuallidar/000004.json data_info.json \
         single-infrastructure-split-data.json background/cam00_day.png background/cam01_night.png \
         background/cameras.json kitti/training/image_2/000004.jpg kitti/training/calib/000004.txt \
         kitti/training/label_2/000004.txt kitti/training/denorm/000004.txt kitti/ImageSets/trainval.txt; do
  [ -f "$T/a/$f" ] || fail "missing $f"
done
grep -q '^Tr_velo_to_cam:' "$T/a/kitti/training/calib/000000.txt" || fail "kitti calib"
[ "$(wc -l < "$T/a/kitti/ImageSets/trainval.txt")" -eq 5 ] || fail "ImageSets"

# --static-bg and --drift-deg add outputs without touching the existing ones: frames before N/2 keep
# their bytes, later frames come from the tilted camera; the static backgrounds are written.
"$CLI" synth --out "$T/e" --cameras 2 --frames 5 --seed 42 --size 320x180 --night 0.4 --static-bg --drift-deg 1 -q >/dev/null \
  || fail "synth --static-bg --drift-deg"
for i in 0 1; do cmp -s "$T/a/image/00000$i.jpg" "$T/e/image/00000$i.jpg" || fail "drift: frame $i changed"; done
for i in 2 3 4; do cmp -s "$T/a/image/00000$i.jpg" "$T/e/image/00000$i.jpg" && fail "drift: frame $i not drifted"; done
cmp -s "$T/a/calib/virtuallidar_to_camera/000004.json" "$T/e/calib/virtuallidar_to_camera/000004.json" && fail "drift: calib not updated"
grep -q '"drift_deg":1.0' "$T/e/data_info.json" || fail "drift: no drift_deg in data_info"
for f in cam00_day_static.png cam01_night_static.png; do [ -f "$T/e/background/$f" ] || fail "missing background/$f"; done
cmp -s "$T/a/background/cam00_day.png" "$T/e/background/cam00_day.png" || fail "--static-bg changed cam00_day.png"
o=$("$CLI" synth --out "$T/d" --cameras 1 --frames 1 --seed 1 --drift-deg 20 2>&1); rc=$?
[ $rc -eq 2 ] && echo "$o" | grep -q -- "--drift-deg: must be in" || fail "bad --drift-deg ($rc): $o"

# --first: frames 3..4 alone equal frames 3..4 of the 0..4 run (held-out frames of the same cameras).
"$CLI" synth --out "$T/f" --cameras 2 --frames 2 --first 3 --seed 42 --size 320x180 --night 0.4 -q >/dev/null || fail "synth --first"
for i in 3 4; do
  for f in image/00000$i.jpg label/camera/00000$i.json calib/virtuallidar_to_camera/00000$i.json kitti/training/label_2/00000$i.txt; do
    cmp -s "$T/a/$f" "$T/f/$f" || fail "--first: $f differs from the full run"
  done
done
[ -f "$T/f/image/000000.jpg" ] && fail "--first: frame 0 written"
grep -q '"camera_id":1' "$T/f/data_info.json" || fail "--first: camera ids"
o=$("$CLI" synth --out "$T/d" --cameras 1 --frames 2 --first 999999 --seed 1 2>&1); rc=$?
[ $rc -eq 2 ] && echo "$o" | grep -q -- "--first: frames" || fail "bad --first ($rc): $o"

out=$("$CLI" eval --gt "$T/a" --pred "$T/a/kitti/training/label_2" -q 2>&1) || fail "eval gt vs gt: $out"
echo "$out" | grep -q 'GT: dair' || fail "eval kind"

o=$("$CLI" synth --out "$T/d" --cameras 1 --frames 1 --seed 1 --size 320by180 2>&1); rc=$?
[ $rc -eq 2 ] && echo "$o" | grep -q -- "--size: expected WxH" || fail "bad --size ($rc): $o"
o=$("$CLI" synth --out "$T/d" --cameras 1 --frames 1 --seed 1 --night 1.5 2>&1); rc=$?
[ $rc -eq 2 ] && echo "$o" | grep -q -- "--night: must be a fraction" || fail "bad --night ($rc): $o"
o=$("$CLI" synth --out "$T/d" --cameras 0 --frames 1 --seed 1 2>&1); rc=$?
[ $rc -eq 2 ] && echo "$o" | grep -q -- "--cameras: must be in 1..99" || fail "bad --cameras ($rc): $o"

# A file that cannot be written inside the parallel frame loop: one error line, exit 2 (no abort).
mkdir -p "$T/a/label/camera/000003.json.tmp" && rm -f "$T/a/label/camera/000003.json" && mv "$T/a/label/camera/000003.json.tmp" "$T/a/label/camera/000003.json"
o=$("$CLI" synth --out "$T/a" --cameras 2 --frames 5 --seed 42 --size 320x180 -q 2>&1); rc=$?
[ $rc -eq 2 ] && echo "$o" | grep -q "label/camera/000003.json: cannot create file" || fail "unwritable label ($rc): $o"

if [ $fails -eq 0 ]; then echo "synth_cli: all checks passed"; exit 0; fi
echo "synth_cli: $fails checks failed"; exit 1
