"""PyTorch runner of bench/compare/bev.sh: the reference's parts (bev_parts.py) chained on the
frame of DIR (each part on the previous part's outputs, as one forward), WARMUP + REPS chains, per
part the median ms; the last chain's outputs written to OUT_PREFIX_<name>.f32; one JSON line.
Usage: run_torch_bev.py KIND DIR THREADS REPS WARMUP OUT_PREFIX [K]"""
import json
import os
import resource
import sys
import time

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bev_parts as P  # noqa: E402


def main():
    kind, d, threads, reps, warmup, out = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), \
        int(sys.argv[5]), sys.argv[6]
    k = int(sys.argv[7]) if len(sys.argv) > 7 else 10
    torch.set_num_threads(threads)
    model, cfg, inp = P.load(kind, d)
    parts, frame = P.parts(kind, model, cfg, inp, k)
    times = {p: [] for p in P.PARTS[kind]}
    with torch.no_grad():
        for i in range(max(1, warmup + reps)):
            t = dict(frame)
            for name in P.PARTS[kind]:
                _, fn, _, outs = parts[name]
                t0 = time.perf_counter()
                res = fn(t)
                dt = (time.perf_counter() - t0) * 1e3
                t.update(zip(outs, res))
                if i >= warmup or warmup + reps == 0:
                    times[name].append(dt)
    for name in P.PARTS[kind]:
        for o in parts[name][3]:
            t[o].float().contiguous().numpy().tofile(f"{out}_{o}.f32")
    med = {p: sorted(v)[len(v) // 2] for p, v in times.items()}
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(json.dumps({"ms": sum(med.values()), "parts": {p: {"ms": m, "times_ms": times[p]} for p, m in med.items()},
                      "rss_mb": rss, "torch": torch.__version__}))


if __name__ == "__main__":
    main()
