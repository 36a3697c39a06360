#!/usr/bin/env python3
"""compare_detect.py GOT.json WANT.json: pro3d detect's JSON of one frame (scripts/test_arm.sh, the
aarch64 run) against the x86-64 generic build's (tests/arm/expected). Same keys, list lengths,
strings and integers; every float within the box-row tolerance of the bundled Pro3D goldens:
|got - want| <= 1e-3 + 2e-3 * |want|. Prints the worst difference; exit 1 on a mismatch."""
import json
import sys

ATOL, RTOL = 1e-3, 2e-3


def walk(got, want, path, worst, bad):
    if isinstance(want, dict):
        if not isinstance(got, dict) or sorted(got) != sorted(want):
            bad.append(f"{path}: keys {sorted(got) if isinstance(got, dict) else type(got)} != {sorted(want)}")
            return
        for k in want:
            walk(got[k], want[k], f"{path}.{k}", worst, bad)
    elif isinstance(want, list):
        if not isinstance(got, list) or len(got) != len(want):
            bad.append(f"{path}: {len(got) if isinstance(got, list) else type(got)} items != {len(want)}")
            return
        for i, (g, w) in enumerate(zip(got, want)):
            walk(g, w, f"{path}[{i}]", worst, bad)
    elif isinstance(want, float) or (isinstance(want, int) and isinstance(got, float)):
        d = abs(float(got) - float(want))
        worst[0] = max(worst[0], d)
        if not d <= ATOL + RTOL * abs(float(want)):
            bad.append(f"{path}: {got} != {want} (|diff| {d:.3g})")
    elif got != want:
        bad.append(f"{path}: {got!r} != {want!r}")


def main():
    got, want = (json.load(open(p)) for p in sys.argv[1:3])
    worst, bad = [0.0], []
    walk(got, want, "$", worst, bad)
    for b in bad[:10]:
        print("compare_detect: " + b)
    print(f"compare_detect: {'FAIL' if bad else 'PASS'} ({sys.argv[1]} vs {sys.argv[2]}; worst |diff| {worst[0]:.3g})")
    sys.exit(1 if bad else 0)


main()
