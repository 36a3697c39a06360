#!/usr/bin/env bash
# pro3d eval end to end on the hand-made fixtures of tests/data/eval (expected values derived in
# tests/test_eval_protocol.cpp: 2 valid cars, FP 0.95, TP 0.9, TP 0.6 -> 1.6667), plus the
# malformed-label errors (exit 2, message naming file and line).
set -u
CLI=${P3D_CLI:?P3D_CLI not set}
D=${P3D_SOURCE_DIR:-.}/tests/data/eval
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
fails=0
fail() { echo "FAIL: $*"; fails=$((fails + 1)); }

out=$("$CLI" eval --gt "$D/gt" --pred "$D/pred" --metric 3d --set loose --json "$T/m.json" --plot "$T/plots" 2>&1)
rc=$?
[ $rc -eq 0 ] || fail "eval exit $rc: $out"
# Frame 000002 has GT but no prediction file: not evaluated (2 valid cars, not 3).
echo "$out" | grep -Eq '^Vehicle +1\.67 +1\.67 +1\.67 +2/2/2$' || fail "summary row: $out"
echo "$out" | grep -Eq '^Pedestrian +0\.00 +0\.00 +0\.00 +1/1/1$' || fail "pedestrian row"
echo "$out" | grep -q 'evaluated 2 frames' || fail "frame count"
grep -q '"KITTI/Car_3D_moderate_loose": 1.66666666666666' "$T/m.json" || fail "json 3D key"
grep -q '"KITTI/Car_BEV_easy_strict": 1.66666666666666' "$T/m.json" || fail "json BEV key"
grep -q '"KITTI/Pedestrian_2D_hard_strict": 0.0' "$T/m.json" || fail "json 2D key"
grep -q '"KITTI/Overall_3D_moderate"' "$T/m.json" || fail "json overall key"
grep -q '"COCO/Car_2D_AP50"' "$T/m.json" || fail "json coco key"
for c in Car Pedestrian Cyclist; do
  [ -s "$T/plots/pr_${c}_3D_loose.png" ] || fail "plot $c"
done
out=$("$CLI" eval --gt "$D/gt" --pred "$D/pred" --metric bev --set strict -q 2>&1) || fail "bev strict"
echo "$out" | grep -q 'BEV AP|R40, strict IoU: Car 0.70' || fail "bev strict header: $out"

# DAIR-V2X-I GT folder (converted with dair2kitti): one Truck -> Car, occluded 1 -> Moderate/Hard.
out=$("$CLI" eval --gt "$D/dair_ok" --pred "$D/pred_one" -q 2>&1) || fail "dair gt: $out"
echo "$out" | grep -q 'GT: dair' || fail "dair kind"
echo "$out" | grep -Eq '^Vehicle .* 0/1/1$' || fail "dair counts: $out"

expect_err() {  # expect_err PRED_DIR GT_DIR PATTERN
  local o rc
  o=$("$CLI" eval --gt "$2" --pred "$1" 2>&1)
  rc=$?
  [ $rc -eq 2 ] || fail "$1: exit $rc (want 2): $o"
  echo "$o" | grep -qF -- "$3" || fail "$1: message '$o' lacks '$3'"
  [ "$(echo "$o" | grep -c "^pro3d: error: ")" -eq 1 ] || fail "$1: not one error line: $o"
}
expect_err "$D/bad_cols" "$D/gt" "bad_cols/000000.txt:2: expected 15 or 16 columns"
expect_err "$D/bad_num" "$D/gt" "bad_num/000000.txt:1: column 14 is not a finite number: '2O.0'"
expect_err "$D/bad_class" "$D/gt" "bad_class/000000.txt:3: unknown object type 'Spaceship'"
expect_err "$D/bad_dims" "$D/gt" "bad_dims/000000.txt:1:"
expect_err "$D/pred_one" "$D/dair_bad" "label/camera/000000.json: object 0: missing key '3d_location'"
expect_err "$D/pred" "$D/no_such_gt" "no_such_gt: ground-truth folder not found"
mkdir -p "$T/p" && cp "$D/pred/000000.txt" "$T/p/000007.txt"
expect_err "$T/p" "$D/gt" "000007.txt: ground-truth label missing for prediction 000007"
# label files are limited to 16 MiB (docs/reliability.md "Limits"), checked before reading
mkdir -p "$T/big" && head -c $((16 * 1024 * 1024 + 1)) /dev/zero | tr '\0' '\n' >"$T/big/000000.txt"
expect_err "$T/big" "$D/gt" "big/000000.txt: file is 16777217 bytes, more than the limit of 16777216 bytes"
o=$("$CLI" eval --gt "$D/gt" --pred "$D/pred" --metric 4d 2>&1); [ $? -eq 2 ] || fail "bad --metric"

if [ $fails -eq 0 ]; then echo "eval_cli: all checks passed"; exit 0; fi
echo "eval_cli: $fails checks failed"; exit 1
