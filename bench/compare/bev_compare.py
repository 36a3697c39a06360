"""BEVHeight / Pro3D 3D branch: engine vs ONNX Runtime vs PyTorch per part (bev_parts.py), same
weights and frame (bev_export.py), one fresh process per (peer, round), peers alternating so a
drift of the host hits all alike. Called by bev.sh.

Per part and peer: the median ms (median of the round medians). The engine runs its whole frame
(bench_bev / bench_pro3d, profiler stages summed per part as bev_parts.ENGINE_STAGES); ORT runs
each part as its own graph on the reference chain's inputs (one session at a time); PyTorch runs
the reference's parts chained. Peak RSS: the engine's and PyTorch's whole frame; ORT's largest
over its parts (the process's peak, one session resident at a time).

Agreement per part output, max |a - b| and max |a - b| / max |ref| (the largest over the part's
outputs), for engine vs torch, ORT vs torch and engine vs ORT. "torch" = the reference chain of
bev_export.py (DIR/ref_<name>.f32; the torch runner's own outputs are checked against it too).
ORT is fed the reference's part inputs, so its figure is the part's own error; the engine runs its
own chain, so its figure includes what earlier parts passed on."""
import argparse
import json
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from dino_compare import load1, mem_available_mb, run, true_peak  # noqa: E402

PARTS = {"bevheight": ["image", "height_net", "lift_pool", "bev_head"],
         "pro3d": ["image", "fusion", "height_net", "lift_pool", "bev_head"]}
STAGES = {"image": ["bev.img_backbone", "bev.img_neck"], "fusion": ["pro3d.fusion"],
          "height_net": ["bev.height_net"], "lift_pool": ["bev.lift_pool"],
          "bev_head": {"bevheight": ["bev.trunk", "bev.bev_neck", "bev.head"],
                       "pro3d": ["pro3d.bev_encoder", "bev.head"]}}  # = bev_parts.ENGINE_STAGES (no torch here)


def stages_of(kind, part):
    s = STAGES[part]
    return s[kind] if isinstance(s, dict) else s


def rd(path):
    return np.fromfile(path, dtype=np.float32)


def cmp(a_path, b_path):
    a, b = rd(a_path), rd(b_path)
    if a.size != b.size:
        raise SystemExit(f"{a_path}: {a.size} values, {b_path}: {b.size}")
    d = np.abs(a.astype(np.float64) - b)
    m = float(np.abs(b).max())
    return float(d.max()), float(d.max() / m) if m > 0 else float(d.max())


def agreement(man, d, prefixes):
    """{part: {pair: {max_abs, max_rel, worst}}} over the part's outputs."""
    out = {}
    for part, p in man["parts"].items():
        r = {}
        for pair, (pa, pb) in prefixes.items():
            best = {"max_abs": 0.0, "max_rel": 0.0, "worst": None}
            for name, _ in p["outputs"]:
                ma, mr = cmp(f"{pa}_{name}.f32", f"{pb}_{name}.f32")
                best["max_abs"] = max(best["max_abs"], ma)
                if mr >= best["max_rel"]:
                    best["max_rel"], best["worst"] = mr, name
            r[pair] = best
        out[part] = r
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--build", required=True, help="the build dir holding bench/bench_bev etc.")
    ap.add_argument("--work", required=True)
    ap.add_argument("--kinds", default="bevheight,pro3d")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--reps", type=int, default=2)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--torch-reps", type=int, default=None)
    ap.add_argument("--torch-warmup", type=int, default=None)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--k", type=int, default=10)
    a = ap.parse_args()
    treps = a.reps if a.torch_reps is None else a.torch_reps
    twarm = a.warmup if a.torch_warmup is None else a.torch_warmup
    t = a.threads
    bench_dir = os.path.join(a.build, "bench")
    peak_runs = [run([os.path.join(bench_dir, "bench_layers"), "--peak-only"], what="FMA peak probe")]
    sys.stderr.write(f"FMA peak ({t} threads, probe): {peak_runs[0]['peak_gflops'].get(str(t))} GFLOP/s\n")
    omp = {"OMP_NUM_THREADS": str(t)}
    node_env = {"NODE_PATH": os.path.join(a.work, "node_modules"), **omp}
    cases = []
    for kind in a.kinds.split(","):
        d = os.path.join(a.work, "bev" if kind == "bevheight" else kind)
        man = json.load(open(os.path.join(d, "parts.json")))
        o = lambda n: os.path.join(d, f"out_t{t}_{n}")  # noqa: E731
        if kind == "bevheight":
            eng_cmd = [os.path.join(bench_dir, "bench_bev"), "--dir", d, "--no-ref", "--rounds", "1"]
        else:
            eng_cmd = [os.path.join(bench_dir, "bench_pro3d"), "--dir", d, "--frame-only"]
        eng_cmd += ["--threads", str(t), "--reps", str(a.reps), "--warmup", str(a.warmup), "--dump", o("engine")]
        rs = {"eng": [], "ort": [], "tor": []}
        sys.stderr.write(f"{kind}, {t} threads, {a.rounds} rounds; MemAvailable {mem_available_mb():.0f} MB\n")
        for r in range(max(1, a.rounds)):
            rs["eng"].append(run(eng_cmd, omp, f"round {r} engine"))
            rs["ort"].append(run(["node", os.path.join(HERE, "run_ort_bev.js"), d, str(t), str(a.reps), str(a.warmup),
                                  o("ort")], node_env, f"round {r} ORT"))
            rs["tor"].append(run([sys.executable, os.path.join(HERE, "run_torch_bev.py"), kind, d, str(t), str(treps),
                                  str(twarm), o("torch"), str(man["K"])], omp, f"round {r} torch"))
        med = lambda v: float(np.median(v))  # noqa: E731

        def eng_stage(x, s):
            v = x["stages"].get(s, {})
            return v.get("engine_ms", v.get("ms", 0.0))

        parts = {}
        for p in PARTS[kind]:
            e = med([sum(eng_stage(x, s) for s in stages_of(kind, p)) for x in rs["eng"]])
            ov = med([x["parts"][p]["ms"] for x in rs["ort"]])
            tv = med([x["parts"][p]["ms"] for x in rs["tor"]])
            parts[p] = {"engine_ms": round(e, 1), "ort_ms": round(ov, 1), "torch_ms": round(tv, 1),
                        "ort_over_engine": round(ov / e, 3) if e > 0 else None,
                        "torch_over_engine": round(tv / e, 3) if e > 0 else None,
                        "engine_stages": {s: round(med([eng_stage(x, s) for x in rs["eng"]]), 1)
                                          for s in stages_of(kind, p)},
                        "ort_load_ms": round(med([x["parts"][p]["load_ms"] for x in rs["ort"]]), 1),
                        "ort_rss_mb": round(max(x["parts"][p]["rss_mb"] for x in rs["ort"]), 1)}
        ref = os.path.join(d, "ref")
        agree = agreement(man, d, {"engine_vs_torch": (o("engine"), ref), "ort_vs_torch": (o("ort"), ref),
                                   "engine_vs_ort": (o("engine"), o("ort")),
                                   "torch_run_vs_torch_export": (o("torch"), ref)})
        e_frame = med([x.get("engine_ms", x.get("frame_ms")) for x in rs["eng"]])
        cases.append({"name": f"{kind}@{man['parts']['image']['inputs'][0][1][2]}x{man['parts']['image']['inputs'][0][1][3]}",
                      "kind": kind, "threads": t, "K": man["K"] if kind == "pro3d" else None,
                      "engine_frame_ms": round(e_frame, 1),
                      "engine_parts_ms": round(sum(v["engine_ms"] for v in parts.values()), 1),
                      "ort_parts_ms": round(sum(v["ort_ms"] for v in parts.values()), 1),
                      "torch_parts_ms": round(sum(v["torch_ms"] for v in parts.values()), 1),
                      "engine_rss_mb": round(max(x["engine_rss_mb"] for x in rs["eng"]), 1),
                      "ort_rss_mb": round(max(x["rss_mb"] for x in rs["ort"]), 1),
                      "torch_rss_mb": round(max(x["rss_mb"] for x in rs["tor"]), 1),
                      "parts": parts, "agreement": agree,
                      "round_ms": {"eng": [round(x.get("engine_ms", x.get("frame_ms")), 1) for x in rs["eng"]],
                                   "ort": [round(x["ms"], 1) for x in rs["ort"]],
                                   "tor": [round(x["ms"], 1) for x in rs["tor"]]},
                      "load1": [x[k] for v in rs.values() for x in v for k in ("load1_before", "load1_after")],
                      "ort_version": rs["ort"][0]["ort"], "torch_version": rs["tor"][0]["torch"]})
    peak_runs.append(run([os.path.join(bench_dir, "bench_layers"), "--peak-only"], what="FMA peak probe"))
    measured = {k: max(float(p["peak_gflops"][k]) for p in peak_runs) for k in peak_runs[0]["peak_gflops"]}
    peak = true_peak(measured)
    print(f"FMA peak ({t} threads): {peak.get(str(t), 0.0):.1f} GFLOP/s (true_peak; probes {measured})")
    for c in cases:
        report(c)
    print(json.dumps({"cases": cases, "peak_gflops": peak, "peak_measured_gflops": measured,
                      "cpu": peak_runs[0].get("cpu"), "isa": peak_runs[0].get("isa"), "load1_end": load1()}))


def report(c):
    print(f"\n{c['name']}" + (f", K = {c['K']} prompts (joint)" if c["K"] else "") +
          f", {c['threads']} threads (ORT {c['ort_version']}, torch {c['torch_version']}); 1-min load "
          f"{min(c['load1']):.2f}-{max(c['load1']):.2f}")
    print(f"{'part':<12}{'engine ms':>11}{'ORT ms':>10}{'torch ms':>11}{'ORT/eng':>9}{'torch/eng':>10}"
          f"   agreement max|d|/max|ref|: eng-torch  ORT-torch  eng-ORT")
    for p, v in c["parts"].items():
        ag = c["agreement"][p]
        print(f"{p:<12}{v['engine_ms']:>11.1f}{v['ort_ms']:>10.1f}{v['torch_ms']:>11.1f}"
              f"{v['ort_over_engine'] or 0:>9.2f}{v['torch_over_engine'] or 0:>10.2f}"
              f"   {ag['engine_vs_torch']['max_rel']:>30.2e}{ag['ort_vs_torch']['max_rel']:>11.2e}"
              f"{ag['engine_vs_ort']['max_rel']:>9.2e}")
    e, o_, t_ = c["engine_parts_ms"], c["ort_parts_ms"], c["torch_parts_ms"]
    print(f"{'sum':<12}{e:>11.1f}{o_:>10.1f}{t_:>11.1f}{o_ / e:>9.2f}{t_ / e:>10.2f}")
    print(f"engine whole frame {c['engine_frame_ms']:.1f} ms; rounds (ms) {c['round_ms']}")
    print(f"peak RSS MB: engine {c['engine_rss_mb']:.0f} (frame), ORT {c['ort_rss_mb']:.0f} (peak over its parts), "
          f"torch {c['torch_rss_mb']:.0f} (frame)")
    worst = max(v["torch_run_vs_torch_export"]["max_abs"] for v in c["agreement"].values())
    print(f"torch runner vs the exported reference chain: max |d| {worst:.3g}")


if __name__ == "__main__":
    main()
