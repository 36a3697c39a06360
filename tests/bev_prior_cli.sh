#!/usr/bin/env bash
# BEVHeight w/ scene prior (config use_prior) end to end: a tiny randomised 6-channel BEVHeight
# exported by reference/export.py runs in `pro3d detect --prior` and its KITTI lines match the
# PyTorch reference pipeline with the same prior; the list mode with --prior-night picks the night
# prior by luma (--night-luma 255: every frame is night) and matches the reference with that
# prior; the two priors give different lines (the prior reaches the network); reference/ref_detect.py
# --prior on the exported file writes the engine's lines. Bad prior input: tests/bev_cli_errors.sh.
set -uo pipefail
CLI=${P3D_CLI:?}
SRC=${P3D_SOURCE_DIR:-.}
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
fail=0
PYTHONPATH="$SRC/reference" /usr/bin/python3 "$SRC/tests/bevgeom/make_detect_case.py" "$T" >/dev/null || exit 1
W="$T/tiny_prior.safetensors"
# same EXPECTED GOT: the comparison of tests/bev_cli_detect.sh (labels exact, values within 2e-3)
same() {
    /usr/bin/python3 - "$1" "$2" <<'PY'
import sys
exp = [l.split() for l in open(sys.argv[1]) if l.strip()]
got = [l.split() for l in open(sys.argv[2]) if l.strip()]
assert len(exp) > 0, "the test case has no expected lines"
assert len(got) == len(exp), f"{len(got)} lines, expected {len(exp)}"
for i, (g, e) in enumerate(zip(got, exp)):
    assert len(g) == 16 and g[:3] == e[:3], f"line {i}: {g[:3]} vs {e[:3]}"
    for c in range(3, 16):
        a, b = float(g[c]), float(e[c])
        tol = 0.05 if 4 <= c <= 7 else 2e-3  # 2D box in pixels; the rest in m / rad / score
        assert abs(a - b) <= tol + 1e-3 * abs(b), f"line {i} col {c}: {a} vs {b}"
PY
}
"$CLI" detect --weights "$W" --image "$T/000042.png" --calib "$T/intr.json,$T/l2c.json" --prior "$T/prior_day.png" \
    --out "$T/day" --threads 2 >/dev/null || { echo "FAIL: detect --prior"; fail=1; }
same "$T/expected_prior_day.txt" "$T/day/000042.txt" || { echo "FAIL: engine vs reference (day prior)"; fail=1; }
/usr/bin/python3 -c "import json,sys; j=json.load(open(sys.argv[1])); assert j['prior'].endswith('prior_day.png') and 'drift' in j, j.keys()" \
    "$T/day/000042.json" || { echo "FAIL: JSON lacks prior / drift"; fail=1; }
"$CLI" detect --weights "$W" --list "$T/list.txt" --prior "$T/prior_day.png" --prior-night "$T/prior_night.png" \
    --night-luma 255 --out "$T/night" -q >"$T/night.log" || { echo "FAIL: detect --list --prior-night"; fail=1; }
grep -q "^2 frame(s)" "$T/night.log" || { echo "FAIL: list run: $(cat "$T/night.log")"; fail=1; }
same "$T/expected_prior_night.txt" "$T/night/000042.txt" || { echo "FAIL: engine vs reference (night prior)"; fail=1; }
if cmp -s "$T/day/000042.txt" "$T/night/000042.txt"; then echo "FAIL: day and night priors give the same lines"; fail=1; fi
# the reference detector on the exported file, with the prior
PYTHONPATH="$SRC/reference" /usr/bin/python3 "$SRC/reference/ref_detect.py" --weights "$W" --list "$T/list.txt" \
    --prior "$T/prior_day.png" --out "$T/ref" || { echo "FAIL: ref_detect.py --prior"; fail=1; }
same "$T/ref/000042.txt" "$T/day/000042.txt" || { echo "FAIL: ref_detect vs engine"; fail=1; }
[ "$fail" = 0 ] && echo "bev_prior_cli: OK"
exit $fail
