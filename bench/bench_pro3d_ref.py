#!/usr/bin/python3
"""Reference side of bench_pro3d (the Pro3D 3D branch, docs/pro3d.md).

  bench_pro3d_ref.py prepare --dir D [--seed S] [--max-prompts 100]
      random weights (seeded; reference/p3d_ref/pro3d_model.py Pro3D at the pro3d_r101 preset)
      as the engine's weights file D/weights.safetensors (graph pro3d, config), one frame
      D/inputs.safetensors (in/img, in/prior [1,3,H,W], in/cam_vec [1,27], in/geom_xyz
      [D,fH,fW,3] of a DAIR-like camera, in/prompt_boxes [100,4] network px, in/prompt_classes
      [100]) and D/flops.json: per-stage GFLOP of one pass, 2 per multiply-add of every Conv2d
      (DCN included when it derives from it), ConvTranspose2d and Linear, counted by forward hooks
      (bev.img_backbone, bev.img_neck, bev.height_net, pro3d.bev_encoder, bev.head).

  bench_pro3d_ref.py run --dir D [--threads 2] [--reps 3] [--warmup 1] [--ks 1,10,50,100] [--sample 10]
      the reference's cost of the fusion + 3D side (prompt encoder, two-way fusion, HeightNet,
      lifting + voxel pooling, BEV encoder, heads, decoding; the image encoder runs once, untimed)
      for each K, joint (one pass) and per_prompt (one pass per prompt; for K > sample, `sample`
      passes scaled by K / sample, as bench_pro3d). One JSON line {"side_over_k": [{K, joint_ms,
      per_prompt_ms}], "threads"}.

Run with PYTHONPATH=reference (the reference package p3d_ref); bench_pro3d sets it."""
import argparse
import json
import os
import statistics
import time


import numpy as np
import torch
import torch.nn as nn

from p3d_ref import bev_model as bm
from p3d_ref import pro3d_model as pm
from p3d_ref import st
from p3d_ref.graphs import bev as gbev

DAIR_CAMERA = {"cam_height": 6.0, "cam_pitch_deg": 12.0, "cam_yaw_deg": 3.0, "focal": 2180.0, "orig_scale": 1.25}


COUNT = [0.0]


def _hook(mod, i, o):
    if isinstance(mod, nn.ConvTranspose2d):
        COUNT[0] += 2.0 * i[0].numel() * mod.out_channels // mod.groups * mod.kernel_size[0] * mod.kernel_size[1]
    elif isinstance(mod, nn.Conv2d):
        COUNT[0] += 2.0 * o.numel() * mod.in_channels // mod.groups * mod.kernel_size[0] * mod.kernel_size[1]
    elif isinstance(mod, nn.Linear):
        COUNT[0] += 2.0 * o.numel() * mod.in_features


def gflop(fn):
    COUNT[0] = 0.0
    r = fn()
    return r, COUNT[0] / 1e9


def prepare(a):
    os.makedirs(a.dir, exist_ok=True)
    cfg = pm.make_config({"preset": "pro3d_r101"})
    torch.manual_seed(a.seed)
    model = pm.randomize_(pm.Pro3D(cfg), a.seed).eval()
    hw = (cfg["final_h"], cfg["final_w"])
    mats = gbev.synthetic_camera(DAIR_CAMERA, hw, 1)
    cam = bm.camera_vector(mats)
    bn = model.backbone.height_net.bn
    bn.running_mean.copy_(cam[0])
    bn.running_var.copy_((0.2 * cam[0].abs() + 0.5) ** 2)
    st.save(os.path.join(a.dir, "weights.safetensors"), dict(model.state_dict()),
            {"graph": "pro3d", "config": json.dumps(cfg, sort_keys=True)})
    g = torch.Generator().manual_seed(a.seed + 1)
    img = torch.randn(1, 3, *hw, generator=g)
    prior = torch.randn(1, 3, *hw, generator=g)
    k = a.max_prompts
    x0 = torch.rand(k, generator=g) * 0.8 * hw[1]
    y0 = torch.rand(k, generator=g) * 0.6 * hw[0] + 0.3 * hw[0]
    boxes = torch.stack([x0, y0, x0 + 20 + torch.rand(k, generator=g) * 200,
                         y0 + 20 + torch.rand(k, generator=g) * 150], 1)
    classes = torch.randint(0, len(cfg["prompt_classes"]), (k,), generator=g).float()
    for m in model.modules():
        if isinstance(m, (nn.Conv2d, nn.Linear)):
            m.register_forward_hook(_hook)
    with torch.no_grad():
        geom = bm.geometry(model.backbone.frustum, mats)
        bb = model.backbone
        x = torch.cat([img, prior], 1)
        feats, f_bb = gflop(lambda: bb.img_backbone(x))
        neck, f_neck = gflop(lambda: bb.img_neck(feats))
        out, f_hn = gflop(lambda: bb.height_net(neck, cam))
        bev = torch.randn(1, cfg["context_channels"], 256, 256, generator=g).abs()
        enc, f_enc = gflop(lambda: model.head.bev_encoder(bev))
        _, f_head = gflop(lambda: [t(model.head.shared_conv(enc)) for t in model.head.task_heads])
    st.save(os.path.join(a.dir, "inputs.safetensors"),
            {"in/img": img, "in/prior": prior, "in/cam_vec": cam, "in/geom_xyz": geom[0, 0].contiguous(),
             "in/prompt_boxes": boxes, "in/prompt_classes": classes}, {"preset": "pro3d_r101"})
    flops = {"bev.img_backbone": f_bb, "bev.img_neck": f_neck, "bev.height_net": f_hn, "pro3d.bev_encoder": f_enc,
             "bev.head": f_head}
    with open(os.path.join(a.dir, "flops.json"), "w") as f:
        json.dump(flops, f)
    print(json.dumps({"prepared": a.dir, "params_m": sum(p.numel() for p in model.parameters()) / 1e6,
                      "gflop": flops}))


def run(a):
    torch.set_num_threads(a.threads)
    ts, meta = st.load(os.path.join(a.dir, "weights.safetensors"))
    cfg = json.loads(meta["config"])
    model = pm.Pro3D(cfg).eval()
    model.load_state_dict({k: torch.from_numpy(np.array(v)) for k, v in ts.items()}, strict=True)
    inp = {k: torch.from_numpy(np.array(v)) for k, v in st.load(os.path.join(a.dir, "inputs.safetensors"))[0].items()}
    mats = gbev.synthetic_camera(DAIR_CAMERA, (cfg["final_h"], cfg["final_w"]), 1)
    geom = inp["in/geom_xyz"][None, None]
    boxes, classes = inp["in/prompt_boxes"], inp["in/prompt_classes"]

    def timed(fn):
        for _ in range(a.warmup):
            fn()
        ms = []
        for _ in range(a.reps):
            t0 = time.perf_counter()
            fn()
            ms.append((time.perf_counter() - t0) * 1e3)
        return statistics.median(ms)

    out, pp_cache = [], {}
    with torch.no_grad():
        bb = model.backbone
        neck = bb.img_neck(bb.img_backbone(model.image_input(inp["in/img"], inp["in/prior"])))
        pe = model.prompt_encoder.dense_pe(neck.shape[2], neck.shape[3])

        def joint(k):
            tokens = model.prompt_encoder(boxes[:k], classes[:k])
            model.detect(model.fusion.fuse(neck, pe, tokens, "joint"), mats, geom)

        def per_prompt(n):
            tokens = model.prompt_encoder(boxes[:n], classes[:n])
            for p in range(n):
                model.detect(model.fusion.fuse(neck, pe, tokens[3 * p:3 * p + 3], "per_prompt"), mats, geom)

        for k in [int(v) for v in a.ks.split(",")]:
            n = min(k, a.sample)
            if n not in pp_cache:
                pp_cache[n] = timed(lambda: per_prompt(n))
            out.append({"K": k, "joint_ms": timed(lambda: joint(k)), "per_prompt_ms": pp_cache[n] * k / n,
                        "per_prompt_passes_run": n})
    print(json.dumps({"side_over_k": out, "threads": a.threads}))


def main():
    p = argparse.ArgumentParser()
    sub = p.add_subparsers(dest="cmd", required=True)
    q = sub.add_parser("prepare")
    q.add_argument("--dir", required=True)
    q.add_argument("--seed", type=int, default=0)
    q.add_argument("--max-prompts", type=int, default=100)
    r = sub.add_parser("run")
    r.add_argument("--dir", required=True)
    r.add_argument("--threads", type=int, default=2)
    r.add_argument("--reps", type=int, default=3)
    r.add_argument("--warmup", type=int, default=1)
    r.add_argument("--ks", default="1,10,50,100")
    r.add_argument("--sample", type=int, default=10)
    a = p.parse_args()
    prepare(a) if a.cmd == "prepare" else run(a)


if __name__ == "__main__":
    main()
