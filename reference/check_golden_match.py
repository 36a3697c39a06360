#!/usr/bin/python3
"""Checks that regenerated goldens match the bundled ones, for every manifest entry (all areas).

  check_golden_match.py --actual DIR [--expected tests/golden] [--manifest tests/golden/manifest.json] [--only S]

For each entry, both files must exist and hold the same tensor names, dtypes and shapes, and the
same metadata (graph, config, input_shape, seed, tolerance). Values: integer tensors exactly;
float tensors element-wise within the bundled file's tolerance (|a - e| <= atol + rtol |e| and
NMSE <= nmse; "out/<name>" uses that output's override; mode "rows" compares per column with
row_atol and, if the row order differs, as sorted rows). Non-finite values must sit at the same
places. Prints one line per mismatch and "N passed, M failed"; exit 1 if any entry fails."""
import argparse
import json
import os
import sys

import numpy as np

from p3d_ref import st

HERE = os.path.dirname(os.path.abspath(__file__))


def tol_for(tol, name):
    t = {"atol": 1e-4, "rtol": 1e-4, "nmse": 1e-7, "mode": "tensor"}
    t.update({k: v for k, v in tol.items() if k != "outputs"})
    if name.startswith("out/") and name[4:] in tol.get("outputs", {}):
        t.update(tol["outputs"][name[4:]])
    return t


def close(a, e, t):
    """Returns None if a matches e under tolerance t, else a short reason."""
    a64, e64 = a.astype(np.float64), e.astype(np.float64)
    fa, fe = np.isfinite(a64), np.isfinite(e64)
    if not np.array_equal(fa, fe):
        return "non-finite values at different places"
    nf = ~fe
    if nf.any() and not np.array_equal(np.nan_to_num(a64[nf], nan=7.0), np.nan_to_num(e64[nf], nan=7.0)):
        return "different non-finite values"
    a64, e64 = a64[fe], e64[fe]
    if a64.size == 0:
        return None
    atol = np.full(e64.shape, float(t["atol"]))
    if t.get("mode") == "rows" and t.get("row_atol") and a.ndim == 2:
        cols = np.array([t["row_atol"][c] if c < len(t["row_atol"]) else t["atol"] for c in range(a.shape[1])])
        atol = np.broadcast_to(cols, a.shape)[fe]
    d = np.abs(a64 - e64)
    bad = d > atol + float(t["rtol"]) * np.abs(e64)
    if bad.any():
        i = int(np.argmax(bad))
        return f"{int(bad.sum())} elements off (first: got {a64[i]!r}, bundled {e64[i]!r})"
    den = max(float((e64 ** 2).sum()), 1e-30)
    nmse = float(((a64 - e64) ** 2).sum()) / den
    if nmse > float(t["nmse"]) and float((e64 ** 2).sum()) > 1e-30:
        return f"nmse {nmse:.3e} > {t['nmse']}"
    return None


def compare_files(exp_path, act_path):
    """List of problems (empty = match)."""
    if not os.path.exists(act_path):
        return ["regenerated file missing"]
    if not os.path.exists(exp_path):
        return ["bundled file missing"]
    et, em = st.load(exp_path)
    at, am = st.load(act_path)
    problems = []
    for k in ("graph", "config", "input_shape", "seed", "tolerance"):
        if em.get(k) != am.get(k):
            problems.append(f"metadata '{k}' differs: bundled {em.get(k)!r}, regenerated {am.get(k)!r}")
    if set(et) != set(at):
        problems.append(f"tensor names differ: only bundled {sorted(set(et) - set(at))[:5]}, "
                        f"only regenerated {sorted(set(at) - set(et))[:5]}")
    try:
        tol = json.loads(em.get("tolerance", "{}"))
    except json.JSONDecodeError:
        return problems + ["bundled metadata 'tolerance' is not JSON"]
    for name in sorted(set(et) & set(at)):
        e, a = et[name], at[name]
        if e.dtype != a.dtype or e.shape != a.shape:
            problems.append(f"{name}: {a.dtype}{list(a.shape)} vs bundled {e.dtype}{list(e.shape)}")
            continue
        if np.issubdtype(e.dtype, np.integer):
            if not np.array_equal(e, a):
                problems.append(f"{name}: integer values differ")
            continue
        t = tol_for(tol, name)
        why = close(a, e, t)
        if why and t.get("mode") == "rows" and a.ndim == 2:
            # Same set of rows in another order (ties in a sort) is still a match.
            sa, se = a[np.lexsort(a.T[::-1])], e[np.lexsort(e.T[::-1])]
            why = close(sa, se, t) and why
        if why:
            problems.append(f"{name}: {why}")
    return problems


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--actual", required=True, help="folder of regenerated goldens")
    ap.add_argument("--expected", default=os.path.join(HERE, "..", "tests", "golden"))
    ap.add_argument("--manifest", default=os.path.join(HERE, "..", "tests", "golden", "manifest.json"))
    ap.add_argument("--only", default=None, help="only entries whose file contains this")
    a = ap.parse_args()
    with open(a.manifest) as f:
        entries = json.load(f)["goldens"]
    passed = failed = 0
    for e in entries:
        if a.only and a.only not in e["file"]:
            continue
        problems = compare_files(os.path.join(a.expected, e["file"]), os.path.join(a.actual, e["file"]))
        if problems:
            failed += 1
            for p in problems[:8]:
                print(f"MISMATCH {e['file']}: {p}")
        else:
            passed += 1
    print(f"golden match: {passed} passed, {failed} failed")
    sys.exit(1 if failed or not passed else 0)


if __name__ == "__main__":
    main()
