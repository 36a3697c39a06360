#!/usr/bin/python3
"""FLOPs of one BEVHeight frame per stage (the reference graph, default preset r101_256x256 at
864x1536), counted by forward hooks: 2 x MACs of every Conv2d, ConvTranspose2d, Linear and DCN
(the deformable conv's MACs; its bilinear sampling is not counted). Stage names as bench_bev's.
Prints one JSON line {"stages": {name: gflop}, "total_gflop": ...}. Used by docs/arm.md.

  PYTHONPATH=reference python3 bench/bev_flops.py [--preset r101_256x256] [--threads 2]"""
import argparse
import json
import os
import sys


import torch
from torch import nn

from p3d_ref import bev_geom
from p3d_ref import bev_model as bm
from p3d_ref.graphs import bev as gbev

DAIR_CAMERA = {"cam_height": 6.0, "cam_pitch_deg": 12.0, "cam_yaw_deg": 3.0, "focal": 2180.0, "orig_scale": 1.25}


def module_flops(m, inp, out):
    if isinstance(m, nn.Conv2d):
        return 2.0 * out.numel() * m.in_channels // m.groups * m.kernel_size[0] * m.kernel_size[1]
    if isinstance(m, nn.ConvTranspose2d):
        return 2.0 * inp[0].numel() * m.out_channels // m.groups * m.kernel_size[0] * m.kernel_size[1]
    if isinstance(m, nn.Linear):
        return 2.0 * out.numel() * m.in_features
    if isinstance(m, bm.DCN):  # conv_offset is a Conv2d child, counted on its own
        return 2.0 * out.numel() * m.weight.shape[1] * 9
    return 0.0


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", default="r101_256x256", choices=sorted(bm.PRESETS))
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    cfg = bm.make_config({"preset": a.preset})
    model = bm.BEVHeight(cfg).eval()
    mats = gbev.synthetic_camera(DAIR_CAMERA, (cfg["final_h"], cfg["final_w"]), 1)
    cam = bm.camera_vector(mats)
    img = torch.randn(1, 3, cfg["final_h"], cfg["final_w"])
    bb, hd = model.backbone, model.head
    current = ["none"]
    flops = {}

    def hook(m, i, o):
        flops[current[0]] = flops.get(current[0], 0.0) + module_flops(m, i, o)

    for m in model.modules():
        m.register_forward_hook(hook)

    def stage(name, fn):
        current[0] = name
        return fn()

    with torch.no_grad():
        geom = bm.geometry(bb.frustum, mats)
        ids = bev_geom.voxel_ids(geom, bb.voxel_size, bb.voxel_coord)
        D, C = bb.D, bb.C
        feats = stage("bev.img_backbone", lambda: bb.img_backbone(img))
        neck = stage("bev.img_neck", lambda: bb.img_neck(feats))
        out = stage("bev.height_net", lambda: bb.height_net(neck, cam))
        bev = stage("bev.lift_pool", lambda: bev_geom.lift_and_pool(out[:, :D].softmax(1), out[:, D:D + C], ids,
                                                                   bb.voxel_num))
        levels = stage("bev.trunk", lambda: [bev] + hd.trunk(bev))
        neck2 = stage("bev.bev_neck", lambda: hd.neck(levels))
        shared = stage("bev.head", lambda: hd.shared_conv(neck2))
        stage("bev.head", lambda: [tk(shared) for tk in hd.task_heads])
    # lift_pool: the outer product prob x context, one multiply-add per (point, channel)
    flops["bev.lift_pool"] = flops.get("bev.lift_pool", 0.0) + 2.0 * out.shape[2] * out.shape[3] * D * C
    stages = {k: round(v / 1e9, 2) for k, v in flops.items() if k != "none"}
    print(json.dumps({"preset": a.preset, "input": [cfg["final_h"], cfg["final_w"]], "stages": stages,
                      "total_gflop": round(sum(stages.values()), 1)}))


if __name__ == "__main__":
    main()
