"""Runs the four peers alternately, one process per (case, peer, round), and reports medians (of the
rounds' medians), ratios, peak RSS (the largest of the rounds) and output agreement (max |y - y_torch| / max |y_torch| on C5). Called by run.sh."""
import argparse
import json
import os
import subprocess
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
JEMALLOC = "/usr/lib/x86_64-linux-gnu/libjemalloc.so.2"


def run(cmd, env_extra=None):
    env = dict(os.environ)
    env.update(env_extra or {})
    p = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if p.returncode != 0:
        sys.stderr.write(p.stderr)
        raise SystemExit(f"failed ({p.returncode}): {' '.join(cmd)}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def rel_err(path, ref):
    a = np.fromfile(path, dtype=np.float32)
    if a.size != ref.size:
        return float("inf")
    return float(np.abs(a - ref).max() / max(np.abs(ref).max(), 1e-30))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--engine", required=True)
    ap.add_argument("--work", required=True)
    ap.add_argument("--depths", default="18,50,101")
    ap.add_argument("--sizes", default="224x224,432x768,864x1536")
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--rounds", type=int, default=3,
                    help="rounds of all four peers per case; each peer's time is the median of its round medians")
    a = ap.parse_args()
    w = a.work
    node_env = {"NODE_PATH": os.path.join(w, "node_modules")}
    cases = []
    print(f"{'case':<22}{'thr':>4}{'engine':>10}{'ort':>10}{'torch':>10}{'torch+je':>10}{'ort/eng':>9}"
          f"{'tje/eng':>9}{'rss eng':>9}{'ort':>7}{'torch':>7}{'tje':>7}  max rel err vs torch (eng, ort, tje)",
          flush=True)
    for d in [int(x) for x in a.depths.split(",")]:
        for sz in a.sizes.split(","):
            h, wd = (int(v) for v in sz.split("x"))
            for t in [int(x) for x in a.threads.split(",")]:
                o = lambda n: os.path.join(w, f"out_{n}.f32")  # noqa: E731
                omp = {"OMP_NUM_THREADS": str(t)}
                # alternate: engine, torch, torch+jemalloc, ort (each a fresh process), `rounds` times,
                # so a drift of the host's speed hits every peer alike
                targs = [sys.executable, os.path.join(HERE, "run_torch.py"), w, str(d), str(h), str(wd), str(t),
                         str(a.reps)]
                rs = {"eng": [], "tor": [], "tje": [], "ort": []}
                for _ in range(max(1, a.rounds)):
                    rs["eng"].append(run([a.engine, "--weights", os.path.join(w, f"resnet{d}.safetensors"), "--depth",
                                          str(d), "--h", str(h), "--w", str(wd), "--threads", str(t), "--reps",
                                          str(a.reps), "--input", os.path.join(w, f"input_{h}x{wd}.f32"), "--output",
                                          o("engine")], omp))
                    rs["tor"].append(run(targs + [o("torch")], omp))
                    rs["tje"].append(run(targs + [o("tje")], dict(omp, LD_PRELOAD=JEMALLOC,
                                                                  MALLOC_CONF="dirty_decay_ms:-1,muzzy_decay_ms:-1")))
                    rs["ort"].append(run(["node", os.path.join(HERE, "run_ort.js"), w, str(d), str(h), str(wd), str(t),
                                          str(a.reps), o("ort")], dict(node_env, **omp)))

                def agg(runs, ms_key, rss_key):  # median time over rounds, the largest peak RSS
                    return {"ms": float(np.median([r[ms_key] for r in runs])), "rss_mb": max(r[rss_key] for r in runs)}

                eng = agg(rs["eng"], "engine_ms", "engine_rss_mb")
                eng = {"engine_ms": eng["ms"], "engine_rss_mb": eng["rss_mb"]}
                tor, tje, ort = (agg(rs[k], "ms", "rss_mb") for k in ("tor", "tje", "ort"))
                ref = np.fromfile(o("torch"), dtype=np.float32)
                errs = [rel_err(o(n), ref) for n in ("engine", "ort", "tje")]
                c = {"name": f"resnet{d}@{h}x{wd}", "threads": t, "engine_ms": round(eng["engine_ms"], 3),
                     "ort_ms": round(ort["ms"], 3), "torch_ms": round(tor["ms"], 3),
                     "torch_jemalloc_ms": round(tje["ms"], 3), "engine_rss_mb": round(eng["engine_rss_mb"], 1),
                     "ort_rss_mb": round(ort["rss_mb"], 1), "torch_rss_mb": round(tor["rss_mb"], 1),
                     "torch_jemalloc_rss_mb": round(tje["rss_mb"], 1), "engine_max_rel_err": errs[0],
                     "ort_max_rel_err": errs[1]}
                cases.append(c)
                print(f"{c['name']:<22}{t:>4}{c['engine_ms']:>10.1f}{c['ort_ms']:>10.1f}{c['torch_ms']:>10.1f}"
                      f"{c['torch_jemalloc_ms']:>10.1f}{c['ort_ms'] / c['engine_ms']:>9.2f}"
                      f"{c['torch_jemalloc_ms'] / c['engine_ms']:>9.2f}{c['engine_rss_mb']:>9.0f}"
                      f"{c['ort_rss_mb']:>7.0f}{c['torch_rss_mb']:>7.0f}{c['torch_jemalloc_rss_mb']:>7.0f}"
                      f"  {errs[0]:.1e} {errs[1]:.1e} {errs[2]:.1e}", flush=True)
    peak = subprocess.run([os.path.join(os.path.dirname(a.engine), "bench_layers"), "--peak-only"],
                          capture_output=True, text=True)
    pk = None
    try:
        pk = json.loads(peak.stdout.strip().splitlines()[-1])["peak_gflops"]
    except Exception:  # bench_layers not built: leave the peak out rather than guess it
        pass
    print(json.dumps({"cases": cases, "peak_gflops": pk}))


if __name__ == "__main__":
    main()
