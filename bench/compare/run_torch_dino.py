"""PyTorch runner of bench/compare/dino.sh: the reference DINO forward (p3d_ref/dino.py, unmodified)
on the engine weights file and the raw input; prints one JSON line (median ms, peak RSS, GFLOP per
stage counted by bench_dino_ref.flop_hooks during the first run).
Usage: run_torch_dino.py WEIGHTS INPUT.f32 H W THREADS REPS WARMUP OUT_PREFIX [--force-topk IDX.i32]
Writes OUT_PREFIX_{logits,boxes,scores}.f32 (last decoder layer's logits [Q, C] and boxes [Q, 4],
the two-stage scores enc_class_max [N]) and OUT_PREFIX_topk.i32 (the selection [Q]) of the last run.
--force-topk: the two-stage top-k returns the given selection instead of its own (torch.topk is
swapped for the duration of the forward; its scores are still computed): the agreement pass that
aligns the reference with another runtime's near-tied selection (dino_compare.py)."""
import json
import os
import resource
import sys
import time
from unittest import mock

import numpy as np
import torch

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from bench_dino_ref import flop_hooks  # noqa: E402
from p3d_ref import dino as D  # noqa: E402
from p3d_ref import st  # noqa: E402


def load(weights):
    sd, meta = st.load(weights)
    model = D.DINO(json.loads(meta["config"])).eval()
    model.load_state_dict({k: torch.from_numpy(v) for k, v in sd.items()}, strict=True)
    return model


def forced_topk(idx):
    """torch.topk for the one call in DeformableTransformer.forward (k = Q over [1, N]): returns idx."""
    real = torch.topk

    def topk(x, k, *args, **kw):
        if x.dim() == 2 and x.shape[0] == 1 and k == idx.numel():
            return x.gather(1, idx), idx
        return real(x, k, *args, **kw)

    return mock.patch.object(torch, "topk", topk)


def main():
    a = sys.argv[1:]
    weights, inp, h, w, threads, reps, warmup, out = a[0], a[1], int(a[2]), int(a[3]), int(a[4]), int(a[5]), \
        int(a[6]), a[7]
    force = a[a.index("--force-topk") + 1] if "--force-topk" in a else None
    torch.set_num_threads(threads)
    model = load(weights)
    x = torch.from_numpy(np.fromfile(inp, dtype=np.float32).reshape(1, 3, h, w))
    flops = {k: 0.0 for k in ["backbone", "neck", "encoder", "query_select", "decoder", "post_process"]}
    hooks = flop_hooks(model, flops)
    times = []
    with torch.no_grad():
        for i in range(max(1, warmup + reps)):
            taps = {}
            t0 = time.perf_counter()
            if force:
                idx = torch.from_numpy(np.fromfile(force, dtype=np.int32).astype(np.int64))[None]
                with forced_topk(idx):
                    logits, boxes = model(x, taps=taps)
            else:
                logits, boxes = model(x, taps=taps)
            dt = (time.perf_counter() - t0) * 1e3
            if i == 0:
                for hk in hooks:
                    hk.remove()
            if i >= warmup:
                times.append(dt)
    for k, v in (("logits", logits), ("boxes", boxes), ("scores", taps["enc_class_max"])):
        v.numpy().astype(np.float32).tofile(f"{out}_{k}.f32")
    taps["topk_idx"].numpy().astype(np.int32).tofile(f"{out}_topk.i32")
    times.sort()
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(json.dumps({"ms": times[len(times) // 2] if times else None, "times_ms": times, "rss_mb": rss,
                      "gflop": {k: v / 1e9 for k, v in flops.items()}, "torch": torch.__version__}))


if __name__ == "__main__":
    main()
