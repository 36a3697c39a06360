#!/usr/bin/python3
"""PyTorch side of bench_bev (the reference BEVHeight graph, CPU, eval, no_grad).

  bench_bev_ref.py prepare --dir D [--preset r101_256x256] [--seed S]
      random weights (seeded) exported as the engine's weights file D/weights.safetensors (the
      export format: released names, graph bevheight, config) and the frame D/inputs.safetensors
      (in/img [1,3,H,W], in/cam_vec [1,27], in/geom_xyz [D,fH,fW,3] of a DAIR-like camera)
  bench_bev_ref.py run --dir D [--threads T] [--warmup W] [--reps N]
      loads D/weights.safetensors into the reference, times W + N forwards per stage, writes the
      last forward's head outputs to D/ref_out.safetensors and prints one JSON line:
      {"stages": {name: median ms}, "total_ms": median, "peak_rss_mb": ...}

Stages match the engine's profiler names. The geometry (frustum -> voxel ids) is precomputed
once for the fixed camera on both sides (the engine's FrustumPlan); the reference times softmax,
the outer product and the index_add voxel pooling in "lift_pool"."""
import argparse
import json
import os
import resource
import sys
import time


import torch

from p3d_ref import bev_geom, st
from p3d_ref import bev_model as bm
from p3d_ref.graphs import bev as gbev

DAIR_CAMERA = {"cam_height": 6.0, "cam_pitch_deg": 12.0, "cam_yaw_deg": 3.0, "focal": 2180.0, "orig_scale": 1.25}


def prepare(a):
    os.makedirs(a.dir, exist_ok=True)
    cfg = bm.make_config({"preset": a.preset})
    torch.manual_seed(a.seed)
    model = bm.randomize_(bm.BEVHeight(cfg), a.seed).eval()
    mats = gbev.synthetic_camera(DAIR_CAMERA, (cfg["final_h"], cfg["final_w"]), 1)
    cam = bm.camera_vector(mats)
    bn = model.backbone.height_net.bn
    bn.running_mean.copy_(cam[0])
    bn.running_var.copy_((0.2 * cam[0].abs() + 0.5) ** 2)
    st.save(os.path.join(a.dir, "weights.safetensors"), dict(model.state_dict()),
            {"graph": "bevheight", "config": json.dumps(cfg, sort_keys=True)})
    g = torch.Generator().manual_seed(a.seed + 1)
    img = torch.randn(1, 3, cfg["final_h"], cfg["final_w"], generator=g)
    with torch.no_grad():
        geom = bm.geometry(model.backbone.frustum, mats)
    st.save(os.path.join(a.dir, "inputs.safetensors"),
            {"in/img": img, "in/cam_vec": cam, "in/geom_xyz": geom[0, 0].contiguous()}, {"preset": a.preset})
    print(json.dumps({"prepared": a.dir, "params_m": sum(p.numel() for p in model.parameters()) / 1e6}))


def run(a):
    torch.set_num_threads(a.threads)
    t, meta = st.load(os.path.join(a.dir, "weights.safetensors"))
    cfg = json.loads(meta["config"])
    model = bm.BEVHeight(cfg).eval()
    model.load_state_dict({k: torch.from_numpy(v).reshape(model.state_dict()[k].shape) for k, v in t.items()},
                          strict=True)
    del t
    inp, _ = st.load(os.path.join(a.dir, "inputs.safetensors"))
    img, cam = torch.from_numpy(inp["in/img"]), torch.from_numpy(inp["in/cam_vec"])
    geom = torch.from_numpy(inp["in/geom_xyz"]).unsqueeze(0).unsqueeze(0)
    bb, hd = model.backbone, model.head
    ids = bev_geom.voxel_ids(geom, bb.voxel_size, bb.voxel_coord)  # fixed camera: once
    D, C = bb.D, bb.C
    times = {}

    def stage(name, fn):
        t0 = time.perf_counter()
        r = fn()
        times.setdefault(name, []).append((time.perf_counter() - t0) * 1e3)
        return r

    def forward():
        feats = stage("bev.img_backbone", lambda: bb.img_backbone(img))
        neck = stage("bev.img_neck", lambda: bb.img_neck(feats))
        out = stage("bev.height_net", lambda: bb.height_net(neck, cam))
        bev = stage("bev.lift_pool", lambda: bev_geom.lift_and_pool(out[:, :D].softmax(1), out[:, D:D + C], ids,
                                                                   bb.voxel_num))
        levels = stage("bev.trunk", lambda: [bev] + hd.trunk(bev))
        neck2 = stage("bev.bev_neck", lambda: hd.neck(levels))

        def head():
            s = hd.shared_conv(neck2)
            return [tk(s) for tk in hd.task_heads]
        return stage("bev.head", head)

    totals = []
    with torch.no_grad():
        for i in range(a.warmup + a.reps):
            if i == a.warmup:
                times.clear()
            t0 = time.perf_counter()
            preds = forward()
            if i >= a.warmup:
                totals.append((time.perf_counter() - t0) * 1e3)
    outs = {f"task{ti}.{k}": v for ti, p in enumerate(preds) for k, v in p.items()}
    st.save(os.path.join(a.dir, "ref_out.safetensors"), outs)

    def med(v):
        v = sorted(v)
        return v[len(v) // 2]

    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(json.dumps({"stages": {k: med(v) for k, v in times.items()}, "total_ms": med(totals), "peak_rss_mb": rss,
                      "threads": a.threads, "reps": a.reps, "torch": torch.__version__}))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("prepare")
    p.add_argument("--dir", required=True)
    p.add_argument("--preset", default="r101_256x256", choices=sorted(bm.PRESETS))
    p.add_argument("--seed", type=int, default=0)
    p = sub.add_parser("run")
    p.add_argument("--dir", required=True)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--warmup", type=int, default=1)
    p.add_argument("--reps", type=int, default=3)
    a = ap.parse_args()
    {"prepare": prepare, "run": run}[a.cmd](a)


if __name__ == "__main__":
    main()
