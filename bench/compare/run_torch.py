"""PyTorch CPU runner for bench/compare: one case, prints one JSON line (median ms, peak RSS).
Usage: run_torch.py DIR DEPTH H W THREADS REPS OUT.f32  (allocator chosen by the caller's env)."""
import json
import os
import resource
import sys
import time

import numpy as np
import torch

from export import build, trunk


def main():
    d, depth, h, w, threads, reps, out = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), \
        int(sys.argv[5]), int(sys.argv[6]), sys.argv[7]
    torch.set_num_threads(threads)
    m = getattr(__import__("torchvision").models, f"resnet{depth}")(weights=None)
    sd = torch.load(os.path.join(d, f"resnet{depth}.pt"))
    m.load_state_dict(sd, strict=False)
    t = trunk(m.eval())
    x = torch.from_numpy(np.fromfile(os.path.join(d, f"input_{h}x{w}.f32"), dtype=np.float32).reshape(1, 3, h, w))
    times = []
    with torch.inference_mode():
        for i in range(2 + reps):
            t0 = time.perf_counter()
            y = t(x)
            dt = (time.perf_counter() - t0) * 1e3
            if i >= 2:
                times.append(dt)
    y.numpy().astype(np.float32).tofile(out)
    times.sort()
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(json.dumps({"ms": times[len(times) // 2], "rss_mb": rss, "out_shape": list(y.shape)}))


if __name__ == "__main__":
    main()
