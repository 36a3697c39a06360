"""DINO: engine vs ONNX Runtime vs PyTorch on the same exported weights and input (dino_export.py),
one fresh process per (peer, round), peers alternating so a drift of the host hits all alike.
Called by dino.sh. Reports per peer the median ms (median of the round medians) and the largest
peak RSS; ORT/engine and torch/engine; the engine's per-stage ms with the reference's GFLOP (FLOP
hooks of bench_dino_ref.py, counted by the torch runner); the encoder GEMMs' GFLOP/s and fraction
of the FMA peak (bench_layers --peak-only, the best of a probe before and after, at least threads x
the 1-thread figure on a host without SMT: true_peak); agreement of the
final logits / boxes (and the two-stage scores) with PyTorch after aligning near-tied selections.

Agreement. DINO's two-stage top-k picks Q of N tokens by score; scores ~1e-6 apart are common and
each runtime sums in its own order, so near-tied tokens swap slots, and a swapped slot's decoder
query (learned tgt_embed[q] + the token's box) differs, which changes every output through the
decoder's self-attention. As the golden runner does (pro3d/tools/golden/golden_dino.cpp,
docs/dino.md "Near-tied encoder scores"), a selection S is accepted for a runtime R iff S is a
descending top-Q of R's OWN scores up to tie_tol (Q distinct tokens, no later slot more than
tie_tol above an earlier one, no unselected token more than tie_tol above the lowest selected);
then R is re-run with S forced:
  engine vs torch: the torch selection, checked on the engine's scores, forced into the engine
                   (bench_dino --topk-in, DinoModel::TopkHook);
  ORT vs torch:    ORT's selection (a graph cannot take a hook), checked on the reference's
                   scores, forced into the reference (run_torch_dino.py --force-topk).
Where the rule fails, the unaligned outputs are compared over the slots that hold the same token
(`matched` < Q). Reported: max |d| of logits [Q, C], boxes [Q, 4], scores [N], slots re-ordered,
the largest gap accepted."""
import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
STAGES = ["backbone", "neck", "encoder", "query_select", "decoder", "post_process"]


def load1():
    with open("/proc/loadavg") as f:
        return float(f.read().split()[0])


def mem_available_mb():
    with open("/proc/meminfo") as f:
        for line in f:
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def run(cmd, env_extra=None, what=""):
    env = dict(os.environ)
    env.update(env_extra or {})
    la = load1()
    t0 = time.time()
    p = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if p.returncode != 0:
        sys.stderr.write(p.stderr[-4000:])
        raise SystemExit(f"failed ({p.returncode}): {' '.join(cmd)}")
    r = json.loads(p.stdout.strip().splitlines()[-1])
    r["load1_before"], r["load1_after"] = la, load1()
    ms = r.get("engine_ms", r.get("ms"))
    sys.stderr.write(f"  {what}: " + (f"{ms:.0f} ms, " if ms is not None else "") +
                     f"process {time.time() - t0:.0f} s, 1-min load {la:.2f} -> {r['load1_after']:.2f}\n")
    return r


def rd(prefix, name, dtype=np.float32):
    return np.fromfile(f"{prefix}_{name}", dtype=dtype)


def near_tie_ok(scores, sel, Q, tol):
    """The golden runner's rule: is `sel` a descending top-Q of `scores` up to tol? (ok, worst gap, why)"""
    s = scores.astype(np.float64)
    if sel.size != Q or len(set(sel.tolist())) != Q or sel.min() < 0 or sel.max() >= s.size:
        return False, 0.0, "not Q distinct valid tokens"
    v = s[sel]
    later_max = np.maximum.accumulate(v[::-1])[::-1]  # max over slots >= q
    inv = np.concatenate([later_max[1:] - v[:-1], [0.0]])
    inv = np.where(np.isnan(inv), 0.0, inv)  # inf - inf: exactly tied +-inf scores
    rest = np.ones(s.size, bool)
    rest[sel] = False
    ex = (s[rest].max() - v.min()) if rest.any() else -np.inf
    ex = 0.0 if np.isnan(ex) else ex
    worst = max(0.0, float(inv.max()), float(ex))
    if inv.max() > tol:
        return False, worst, f"slot {int(inv.argmax())} below a later slot by {inv.max():.3g}"
    if ex > tol:
        return False, worst, f"an unselected token above the lowest selected by {ex:.3g}"
    return True, worst, ""


def diff(a_prefix, b_prefix, Q, C, slots=None):
    """max |a - b| of logits / boxes (over `slots`, default all) and of scores."""
    out = {}
    for k, width in (("logits", C), ("boxes", 4)):
        a, b = rd(a_prefix, f"{k}.f32").reshape(Q, width), rd(b_prefix, f"{k}.f32").reshape(Q, width)
        if slots is not None:
            a, b = a[slots], b[slots]
        out[f"{k}_max_abs"] = float(np.abs(a - b).max()) if a.size else None
        out[f"{k}_ref_max_abs"] = float(np.abs(b).max()) if b.size else None
    sa, sb = rd(a_prefix, "scores.f32"), rd(b_prefix, "scores.f32")
    fin = np.isfinite(sa) & np.isfinite(sb)
    out["scores_max_abs"] = float(np.abs(sa[fin] - sb[fin]).max())
    return out


def agreement(name, own_prefix, ref_prefix, Q, C, tol, scores_prefix, sel_prefix, rerun):
    """own vs ref; where their selections differ: the rule on scores_prefix's scores for
    sel_prefix's selection, then rerun() -> (prefix, prefix) of the aligned pair."""
    mine, ref = rd(own_prefix, "topk.i32", np.int32), rd(ref_prefix, "topk.i32", np.int32)
    same = int((mine == ref).sum())
    r = {"Q": Q, "moved": Q - same, "worst_gap": 0.0}
    if same == Q:
        r.update(aligned=True, matched=Q, **diff(own_prefix, ref_prefix, Q, C))
        return r
    ok, r["worst_gap"], why = near_tie_ok(rd(scores_prefix, "scores.f32"), rd(sel_prefix, "topk.i32", np.int32),
                                          Q, tol)
    if ok:
        a_prefix, b_prefix = rerun()
        sa, sb = rd(a_prefix, "topk.i32", np.int32), rd(b_prefix, "topk.i32", np.int32)
        r.update(aligned=bool((sa == sb).all()), matched=int((sa == sb).sum()), **diff(a_prefix, b_prefix, Q, C))
    else:
        slots = np.where(mine == ref)[0]
        r.update(aligned=False, why=why, matched=int(slots.size), **diff(own_prefix, ref_prefix, Q, C, slots))
    sys.stderr.write(f"  agreement {name}: {r}\n")
    return r


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--engine", required=True)
    ap.add_argument("--work", required=True)
    ap.add_argument("--tag", default="dino")
    ap.add_argument("--sizes", default="864x1536")
    ap.add_argument("--threads", default="2")
    ap.add_argument("--reps", type=int, default=2)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--torch-reps", type=int, default=None, help="default --reps")
    ap.add_argument("--torch-warmup", type=int, default=None, help="default --warmup")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--tie-tol", type=float, default=1e-4, help="the golden's topk_idx tie_tol")
    a = ap.parse_args()
    treps = a.reps if a.torch_reps is None else a.torch_reps
    twarm = a.warmup if a.torch_warmup is None else a.torch_warmup
    w = a.work
    bench_layers = os.path.join(os.path.dirname(a.engine), "bench_layers")
    peak_runs = [run([bench_layers, "--peak-only"], what="FMA peak probe")]
    node_env = {"NODE_PATH": os.path.join(w, "node_modules")}
    cases = []
    for sz in a.sizes.split(","):
        h, wd = (int(v) for v in sz.split("x"))
        W = os.path.join(w, f"{a.tag}.safetensors")
        X = os.path.join(w, f"{a.tag}_input_{h}x{wd}.f32")
        O = os.path.join(w, f"{a.tag}_{h}x{wd}.onnx")
        for t in [int(x) for x in a.threads.split(",")]:
            omp = {"OMP_NUM_THREADS": str(t)}
            o = lambda n: os.path.join(w, f"out_{a.tag}_{h}x{wd}_t{t}_{n}")  # noqa: E731
            eng_cmd = [a.engine, "--weights", W, "--input", X, "--h", str(h), "--w", str(wd), "--threads", str(t)]
            tor_cmd = [sys.executable, os.path.join(HERE, "run_torch_dino.py"), W, X, str(h), str(wd), str(t)]
            rs = {"eng": [], "ort": [], "tor": []}
            sys.stderr.write(f"{a.tag} {h}x{wd}, {t} threads, {a.rounds} rounds; MemAvailable "
                             f"{mem_available_mb():.0f} MB\n")
            for r in range(max(1, a.rounds)):
                rs["eng"].append(run(eng_cmd + ["--reps", str(a.reps), "--warmup", str(a.warmup), "--output",
                                                o("engine"), "--encoder-gemms"], omp, f"round {r} engine"))
                rs["ort"].append(run(["node", os.path.join(HERE, "run_ort_dino.js"), O, X, str(h), str(wd), str(t),
                                      str(a.reps), str(a.warmup), o("ort")], dict(node_env, **omp),
                                     f"round {r} ORT"))
                rs["tor"].append(run(tor_cmd + [str(treps), str(twarm), o("torch")], omp, f"round {r} torch"))
            med = lambda runs, k: float(np.median([x[k] for x in runs]))  # noqa: E731
            eng_ms, ort_ms, tor_ms = med(rs["eng"], "engine_ms"), med(rs["ort"], "ms"), med(rs["tor"], "ms")
            e0 = rs["eng"][0]
            Q, N = len(rd(o("torch"), "topk.i32", np.int32)), e0.get("tokens")
            C = rd(o("torch"), "logits.f32").size // Q

            # agreement, aligned as in the docstring
            def eng_rerun():
                run(eng_cmd + ["--reps", "1", "--warmup", "0", "--output", o("engine_aligned"), "--topk-in",
                               o("torch") + "_topk.i32"], omp, "engine with the torch selection")
                return o("engine_aligned"), o("torch")

            def ort_rerun():
                run(tor_cmd + ["1", "0", o("torch_ort_sel"), "--force-topk", o("ort") + "_topk.i32"], omp,
                    "torch with the ORT selection")
                return o("ort"), o("torch_ort_sel")

            agree = {"engine_vs_torch": agreement("engine vs torch", o("engine"), o("torch"), Q, C, a.tie_tol,
                                                  o("engine"), o("torch"), eng_rerun),
                     "ort_vs_torch": agreement("ORT vs torch", o("ort"), o("torch"), Q, C, a.tie_tol,
                                               o("torch"), o("ort"), ort_rerun)}
            gflop = rs["tor"][0]["gflop"]
            scope = lambda k: float(np.median([x["scopes"].get(k, 0.0) for x in rs["eng"]]))  # noqa: E731
            stages = {s: {"engine_ms": scope("dino." + s), "gflop": gflop[s]} for s in STAGES}
            eg = {k: float(np.median([x["encoder_gemms"][k]["ms"] for x in rs["eng"]]))
                  for k in ("value_proj", "sampling_offsets", "attention_weights", "output_proj", "ffn")}
            egf = {k: e0["encoder_gemms"][k]["gflop"] for k in eg}
            cases.append({"name": f"{a.tag}@{h}x{wd}", "threads": t, "engine_ms": round(eng_ms, 1),
                          "ort_ms": round(ort_ms, 1), "torch_ms": round(tor_ms, 1),
                          "ort_over_engine": round(ort_ms / eng_ms, 3), "torch_over_engine": round(tor_ms / eng_ms, 3),
                          "engine_rss_mb": round(max(x["engine_rss_mb"] for x in rs["eng"]), 1),
                          "ort_rss_mb": round(max(x["rss_mb"] for x in rs["ort"]), 1),
                          "torch_rss_mb": round(max(x["rss_mb"] for x in rs["tor"]), 1),
                          "round_ms": {k: [round(x.get("engine_ms", x.get("ms")), 1) for x in v] for k, v in rs.items()},
                          "load1": [x[k] for v in rs.values() for x in v for k in ("load1_before", "load1_after")],
                          "tokens": N, "queries": Q, "classes": C, "stages": stages,
                          "scopes": {k: scope(k) for k in e0["scopes"]}, "enc_layers": e0["encoder_gemms"]["layers"],
                          "encoder_gemm_ms": eg, "encoder_gemm_gflop": egf, "agreement": agree,
                          "ort_version": rs["ort"][0].get("ort"), "torch_version": rs["tor"][0].get("torch")})
    peak_runs.append(run([bench_layers, "--peak-only"], what="FMA peak probe"))
    measured = {k: max(float(p["peak_gflops"][k]) for p in peak_runs) for k in peak_runs[0]["peak_gflops"]}
    peak = true_peak(measured)
    for c in cases:
        report(c, peak)
    print(json.dumps({"cases": cases, "peak_gflops": peak, "peak_measured_gflops": measured, "cpu": peak_runs[0].get("cpu"),
                      "isa": peak_runs[0].get("isa")}))


def true_peak(measured):
    """The T-thread FMA peak: the probe's T-thread figure, but at least T x its 1-thread figure where
    no SMT siblings share a core and T <= cpus (what free cpus reach: on a loaded host the T-thread
    probe finds no block with all T cpus free)."""
    try:
        with open("/sys/devices/system/cpu/cpu0/topology/thread_siblings_list") as f:
            smt = any(ch in f.read() for ch in ",-")
    except OSError:
        smt = True
    out = {}
    for k, v in measured.items():
        t = int(k)
        out[k] = v if smt or t > (os.cpu_count() or 1) else max(v, t * measured.get("1", 0.0))
    return out


def report(c, peak):
    t, pk = c["threads"], peak.get(str(c["threads"]))
    print(f"\n{c['name']}, {t} threads (ORT {c['ort_version']}, torch {c['torch_version']}); 1-min load "
          f"{min(c['load1']):.2f}-{max(c['load1']):.2f}; FMA peak {pk:.1f} GFLOP/s (true_peak)")
    print(f"{'peer':<8}{'median ms':>11}{'x engine':>10}{'peak RSS MB':>13}   rounds (ms)")
    for k, n in (("eng", "engine"), ("ort", "ort"), ("tor", "torch")):
        ms = c[f"{n}_ms"]
        print(f"{n:<8}{ms:>11.1f}{ms / c['engine_ms']:>10.2f}{c[f'{n}_rss_mb']:>13.0f}   {c['round_ms'][k]}")
    print(f"\nengine per stage (median of the rounds; GFLOP = the reference's FLOP hooks)\n"
          f"{'stage':<14}{'ms':>9}{'GFLOP':>9}{'GF/s':>8}")
    for s, v in c["stages"].items():
        print(f"{s:<14}{v['engine_ms']:>9.1f}{v['gflop']:>9.1f}"
              f"{v['gflop'] / v['engine_ms'] * 1e3 if v['engine_ms'] > 0 else 0:>8.1f}")
    for k in ("dino.encoder.self_attn", "attn.msda_sample", "dino.encoder.ffn", "dino.encoder.norm"):
        print(f"  {k:<24}{c['scopes'].get(k, 0.0):>9.1f} ms")
    L, g, gf = c["enc_layers"], c["encoder_gemm_ms"], c["encoder_gemm_gflop"]
    print(f"\nencoder GEMMs ({L} layers, {c['tokens']} rows; % of the {t}-thread FMA peak {pk:.1f} GFLOP/s)")
    ffn_situ = c["scopes"].get("dino.encoder.ffn", 0.0)
    rows = [("FFN in the network (dino.encoder.ffn)", L * gf["ffn"], ffn_situ)]
    rows += [(f"{k} alone (layer 0, x {L})", L * gf[k], L * g[k]) for k in g]
    proj = ("value_proj", "sampling_offsets", "attention_weights", "output_proj")
    rows.append(("projections alone, together", L * sum(gf[k] for k in proj), L * sum(g[k] for k in proj)))
    rows.append(("all: FFN in network + projections alone", L * sum(gf.values()),
                 ffn_situ + L * sum(g[k] for k in proj)))
    for n, f, ms in rows:
        print(f"  {n:<42}{f:>7.1f} GFLOP{ms:>8.1f} ms{f / ms * 1e3:>7.1f} GF/s{100 * f / ms * 1e3 / pk:>6.1f} %")
    sa = c["scopes"].get("dino.encoder.self_attn", 0.0) - c["scopes"].get("attn.msda_sample", 0.0)
    fp = L * sum(gf[k] for k in proj)
    print(f"  (in the network, self_attn - msda_sample = {sa:.1f} ms: the projections + the q = src + pos add,"
          f" less the decoder's sampling: {fp / sa * 1e3:.1f} GF/s on their {fp:.1f} GFLOP)")
    print("\nagreement with torch (max |d|, after the near-tie alignment)")
    for k, v in c["agreement"].items():
        print(f"  {k}: aligned {v['aligned']}, slots re-ordered {v['moved']} of {v['Q']} (largest gap "
              f"{v['worst_gap']:.3g}), matched {v['matched']}; logits {v['logits_max_abs']:.3g} (of "
              f"{v['logits_ref_max_abs']:.3g}), boxes {v['boxes_max_abs']:.3g}, scores {v['scores_max_abs']:.3g}"
              + (f"; not aligned: {v['why']}" if v.get("why") else ""))


if __name__ == "__main__":
    main()
