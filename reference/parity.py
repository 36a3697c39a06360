#!/usr/bin/python3
"""Engine vs reference on the same frames (docs/models.md "Engine vs reference"): pairs the KITTI
lines of two prediction folders and compares their `pro3d eval` AP.

  /usr/bin/python3 reference/parity.py --cli PRO3D --gt DATA --eng DIR --ref DIR [--frames ID,ID,...]
      [--cut 0.3] [--band 1e-3] [--json OUT]

Lines: every line of one side needs a twin on the other (same 3D location within 5 cm, score
within 2e-3); a line without one is "at the cut" when its score is within --band of the export
cut (the other side's copy of the box fell on the other side of the cut: a float-rounding flip,
the two pipelines' scores differ by ~1e-6), else "lone". AP: the 18 KITTI R40 3D / BEV values
(Car / Pedestrian / Cyclist, easy / moderate / hard, loose set) of each side, raw and with every
line of score <= cut + band removed from both sides ("banded": the same boxes scored on both
sides, the cut's coin flips taken out). Prints one line; --json writes every number. Exit 0
(the caller asserts on the numbers); bad input: one line, exit 2."""
import argparse
import glob
import json
import os
import subprocess
import sys
import tempfile

TOL_S, TOL_M = 2e-3, 0.05
KEYS = [f"KITTI/{c}_{m}_{lv}_loose" for c in ("Car", "Pedestrian", "Cyclist") for m in ("3D", "BEV")
        for lv in ("easy", "moderate", "hard")]


def die(msg):
    print(f"parity: {msg}", file=sys.stderr)
    sys.exit(2)


def lines(path):
    try:
        with open(path) as fh:
            rows = [ln.split() for ln in fh if ln.strip()]
    except OSError as e:
        die(f"{path}: cannot read ({e.strerror})")
    try:
        return [(r[0], [float(v) for v in r[3:]], " ".join(r)) for r in rows]
    except ValueError:
        die(f"{path}: not KITTI label lines")


def twin(x, pool):
    for t, v, _ in pool:
        if abs(v[12] - x[1][12]) <= TOL_S and all(abs(a - b) <= TOL_M for a, b in zip(v[8:11], x[1][8:11])):
            return t
    return None


def evaluate(cli, gt, frames, side, keep, tmp):
    """AP of the lines of `side` (frame -> lines) that pass keep(score)."""
    d = tempfile.mkdtemp(dir=tmp)
    for f in frames:
        with open(os.path.join(d, f + ".txt"), "w") as fh:
            fh.write("".join(ln[2] + "\n" for ln in side[f] if keep(ln[1][12])))
    js = os.path.join(d, "metrics.json")
    r = subprocess.run([cli, "eval", "--gt", gt, "--pred", d, "--json", js, "-q"], capture_output=True, text=True)
    if r.returncode != 0:
        die(f"{cli} eval failed: {(r.stderr or r.stdout).strip().splitlines()[-1:]}")
    with open(js) as fh:
        m = json.load(fh)
    return {k: m[k] for k in KEYS}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cli", required=True)
    ap.add_argument("--gt", required=True)
    ap.add_argument("--eng", required=True)
    ap.add_argument("--ref", required=True)
    ap.add_argument("--frames", help="comma-separated frame ids (default: every NNNNNN.txt of --eng)")
    ap.add_argument("--cut", type=float, default=0.3)
    ap.add_argument("--band", type=float, default=1e-3)
    ap.add_argument("--json")
    a = ap.parse_args()
    frames = a.frames.split(",") if a.frames else sorted(os.path.basename(p)[:-4] for p in glob.glob(os.path.join(a.eng, "*.txt")))
    if not frames:
        die(f"{a.eng}: no prediction files")
    eng = {f: lines(os.path.join(a.eng, f + ".txt")) for f in frames}
    ref = {f: lines(os.path.join(a.ref, f + ".txt")) for f in frames}
    n = paired = same_type = 0
    lone, at_cut = [], []
    for f in frames:
        for side, other, who in ((eng[f], ref[f], "engine"), (ref[f], eng[f], "reference")):
            for x in side:
                n += 1
                t = twin(x, other)
                if t is not None:
                    paired += 1
                    same_type += t == x[0]
                    continue
                (at_cut if x[1][12] <= a.cut + a.band else lone).append(f"{f} {who}: {x[2]}")
    with tempfile.TemporaryDirectory() as tmp:
        raw = [evaluate(a.cli, a.gt, frames, s, lambda v: True, tmp) for s in (eng, ref)]
        band = [evaluate(a.cli, a.gt, frames, s, lambda v: v > a.cut + a.band, tmp) for s in (eng, ref)]
    d_raw = max(abs(raw[0][k] - raw[1][k]) for k in KEYS)
    d_band = max(abs(band[0][k] - band[1][k]) for k in KEYS)
    out = dict(frames=len(frames), lines=n, paired=paired, same_type=same_type, at_cut=at_cut, lone=lone,
               max_diff_raw=d_raw, max_diff_banded=d_band, engine=raw[0], reference=raw[1],
               engine_banded=band[0], reference_banded=band[1])
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(out, fh, indent=1)
    for ln in lone:
        print(f"parity: no twin: {ln}")
    print(f"parity: {len(frames)} frames, {paired} of {n} lines paired ({same_type} of the same type), "
          f"{len(at_cut)} at the cut (score <= {a.cut} + {a.band:g}), {len(lone)} lone; "
          f"max |AP engine - reference| raw {d_raw:.4f}, banded {d_band:.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
