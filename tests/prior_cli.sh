#!/usr/bin/env bash
# pro3d prior end to end on SynRoad: both methods reconstruct the camera's static scene (its
# rendered empty background plus parked vehicles, `synth --static-bg`) above a PSNR floor, the
# output does not depend on the thread count, DAIR and KITTI box files give the same prior, the
# day/night split writes both priors, and every bad input exits 2 with one line naming the file.
set -u
CLI=${P3D_CLI:?P3D_CLI not set}
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
fails=0
fail() { echo "FAIL: $*"; fails=$((fails + 1)); }

"$CLI" synth --out "$T/s" --cameras 1 --frames 20 --seed 11 --size 480x270 --night 0 --static-bg -q >/dev/null \
  || fail "synth"
REF="$T/s/background/cam00_day_static.png"
[ -f "$REF" ] || fail "synth --static-bg wrote no $REF"

# PSNR floor 30 dB (docs/pro3d.md "Scene prior"): on these 20 noisy JPEG frames the median gives
# 31.6 dB and mask-mean 32.0 dB, while one frame alone gives 23.8 dB and the plain mean with no
# masking (empty box files) 27.5 dB: a prior that does not remove the objects fails (checked below).
psnr_of() { sed -n 's/.*PSNR \([0-9.]*\) dB.*/\1/p'; }
above() { awk -v a="$1" -v b="$2" 'BEGIN { exit !(a > b) }'; }
o=$("$CLI" prior --frames "$T/s/image" --method median --out "$T/med.png" --psnr-ref "$REF" --threads 1 2>&1) \
  || fail "median: $o"
p=$(echo "$o" | psnr_of); above "${p:-0}" 30 || fail "median PSNR ${p:-?} <= 30 dB: $o"
o=$("$CLI" prior --frames "$T/s/image" --boxes "$T/s/label/camera" --out "$T/mm.png" --psnr-ref "$REF" --threads 2 2>&1) \
  || fail "mask-mean: $o"
p=$(echo "$o" | psnr_of); above "${p:-0}" 30 || fail "mask-mean PSNR ${p:-?} <= 30 dB: $o"
mkdir -p "$T/nobox"; for f in "$T"/s/image/*.jpg; do b=$(basename "$f" .jpg); echo '{"detections": []}' > "$T/nobox/$b.json"; done
o=$("$CLI" prior --frames "$T/s/image" --boxes "$T/nobox" --out "$T/plain.png" --psnr-ref "$REF" 2>&1) || fail "plain mean: $o"
p0=$(echo "$o" | psnr_of); above 30 "${p0:-99}" || fail "the unmasked mean passes the floor (${p0:-?} dB): the floor proves nothing"
"$CLI" prior --frames "$T/s/image" --boxes "$T/s/label/camera" --out "$T/mm1.png" --threads 1 >/dev/null 2>&1 \
  && cmp -s "$T/mm.png" "$T/mm1.png" || fail "mask-mean differs between 1 and 2 threads"
"$CLI" prior --frames "$T/s/image" --boxes "$T/s/kitti/training/label_2" --out "$T/mmk.png" >/dev/null 2>&1 \
  && cmp -s "$T/mm.png" "$T/mmk.png" || fail "KITTI label boxes give another prior than DAIR labels"
o=$("$CLI" prior --frames "$T/s/image" --method median --max-frames 1 --out "$T/one.png" --psnr-ref "$REF" 2>&1)
p1=$(echo "$o" | psnr_of); above "$p" "${p1:-99}" || fail "20 frames (${p} dB) not better than 1 (${p1:-?} dB)"
ls "$T"/*.tmp >/dev/null 2>&1 && fail "temporary output left behind"

# Day/night: camera 1 of seed 5 (night frames mean luma 27-32, day 74-88; docs/pro3d.md): the
# split must agree with SynRoad's own night flags.
"$CLI" synth --out "$T/n" --cameras 2 --frames 16 --seed 5 --size 320x180 --night 0.5 -q >/dev/null || fail "synth night"
mkdir -p "$T/cam1"; want=0
for i in 01 03 05 07 09 11 13 15; do
  cp "$T/n/image/0000$i.jpg" "$T/cam1/"
  sed -n "$((10#$i + 1))p" <(grep -o '"night":[a-z]*' "$T/n/data_info.json") | grep -q true && want=$((want + 1))
done
o=$("$CLI" prior --frames "$T/cam1" --method median --split day-night --out "$T/dn.png" 2>&1) || fail "split: $o"
[ -f "$T/dn_day.png" ] && [ -f "$T/dn_night.png" ] || fail "split did not write dn_day.png and dn_night.png"
[ "$want" -gt 0 ] && echo "$o" | grep -q "($((8 - want)) day, $want night)" || fail "split != data_info ($want night): $o"

# Bad inputs: exit 2, exactly one line on stderr, naming the offending file.
bad() {  # name, expected substring, args...
  local name=$1 want=$2; shift 2
  local err rc
  err=$("$CLI" prior "$@" 2>&1 >/dev/null); rc=$?
  [ $rc -eq 2 ] || { fail "$name: exit $rc (want 2): $err"; return; }
  [ "$(printf '%s\n' "$err" | wc -l)" -eq 1 ] || fail "$name: not one line: $err"
  printf '%s' "$err" | grep -qF -- "$want" || fail "$name: '$want' not in: $err"
}
mkdir -p "$T/empty" "$T/junk" "$T/sizes" "$T/bx"
cp "$T/s/image/000000.jpg" "$T/junk/a.jpg"; echo "not an image" > "$T/junk/b.jpg"
cp "$T/s/image/000000.jpg" "$T/sizes/a.jpg"; cp "$T/n/image/000000.jpg" "$T/sizes/b.jpg"
cp "$T/s/label/camera/000000.json" "$T/bx/000000.json"; echo '{"detections": [{"box": [1, 2]}]}' > "$T/bx/000001.json"
mkdir -p "$T/bx0"; cp "$T/s/label/camera/000000.json" "$T/bx0/"
bad "empty folder" "$T/empty: no image files" --frames "$T/empty" --method median --out "$T/x.png"
bad "missing folder" "$T/nope: not a folder" --frames "$T/nope" --method median --out "$T/x.png"
bad "unreadable image" "$T/junk/b.jpg: cannot decode" --frames "$T/junk" --method median --out "$T/x.png"
bad "frame sizes" "$T/sizes/b.jpg: frame is 320x180, the first frame was 480x270" \
  --frames "$T/sizes" --method median --out "$T/x.png"
bad "bad box file" "$T/bx/000001.json: detections[0].box" --frames "$T/s/image" --boxes "$T/bx" --out "$T/x.png"
bad "missing box file" "$T/bx0/000001.json: no box file" --frames "$T/s/image" --boxes "$T/bx0" --out "$T/x.png"
bad "unknown method" "--method 'mean': unknown method" --frames "$T/s/image" --method mean --out "$T/x.png"
bad "no boxes" "give exactly one of --detector W and --boxes DIR" --frames "$T/s/image" --out "$T/x.png"
bad "bad detector" "$T/s/image/000000.jpg" --frames "$T/s/image" --detector "$T/s/image/000000.jpg" --out "$T/x.png"
bad "no video" "$T/v.mp4: no such video file" --video "$T/v.mp4" --method median --out "$T/x.png"
bad "junk video" "$T/junk/b.jpg" --video "$T/junk/b.jpg" --method median --out "$T/x.png"
bad "jpeg out" "$T/x.jpg: the output must be a .png" --frames "$T/s/image" --method median --out "$T/x.jpg"
bad "no night" "--split day-night found 20 day and 0 night frames" --frames "$T/s/image" --method median \
  --split day-night --out "$T/x.png"
bad "psnr ref size" "$T/n/background/cam00_day.png: reference is 320x180" --frames "$T/s/image" --method median \
  --out "$T/x.png" --psnr-ref "$T/n/background/cam00_day.png"
[ -f "$T/x.png" ] && fail "a failed run left $T/x.png"

if [ $fails -eq 0 ]; then echo "prior_cli: all checks passed"; exit 0; fi
echo "prior_cli: $fails checks failed"; exit 1
