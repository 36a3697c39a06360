#!/usr/bin/python3
"""Helpers of tests/bev_export_*.sh (checkpoint -> export -> engine == reference).

  bev_export_check.py ckpt    --preset P [--config JSON] [--seed S] --out X.ckpt
      a Lightning checkpoint with EXACTLY the released BEVHeight key names and shapes (random
      weights); asserts the entry count (1167 for R101, 861 for R50) and spot shapes (docs/bevheight.md)
  bev_export_check.py released
      both released configs at the released resolution: entry counts, spot shapes, frustum shape
  bev_export_check.py verify  --ckpt X.ckpt --weights W.safetensors
      the exported file holds every checkpoint entry (names without "model.", same shapes and
      values, nothing else) and metadata graph = bevheight + a config that rebuilds the model
  bev_export_check.py golden  --ckpt X.ckpt --weights W.safetensors [--batch B] [--seed S] --out G
      G = W's tensors and metadata + in/img, in/cam_vec, in/geom_xyz + the reference outputs of
      every stage (graph "bevheight": `pro3d golden G` runs the exported file as the CLI would)"""
import argparse
import json
import os
import sys


import torch

from p3d_ref import bev_geom, export_bev, st
from p3d_ref import bev_model as bm
from p3d_ref.graphs import bev as gbev

EXPECTED_ENTRIES = {101: 1167, 50: 861}
# released shapes, docs/bevheight.md (shapes that do not depend on the input resolution or BEV size)
SPOT_SHAPES = {
    "backbone.img_backbone.conv1.weight": (64, 3, 7, 7),
    "backbone.img_neck.deblocks.0.0.weight": (128, 256, 4, 4),
    "backbone.img_neck.deblocks.2.0.weight": (1024, 128, 1, 1),
    "backbone.img_neck.deblocks.3.0.weight": (2048, 128, 2, 2),
    "backbone.height_net.reduce_conv.0.weight": (512, 512, 3, 3),
    "backbone.height_net.height_mlp.fc1.weight": (512, 27),
    "backbone.height_net.bn.running_mean": (27,),
    "backbone.height_net.height_conv.3.conv1.weight": (512, 2560, 1, 1),
    "backbone.height_net.height_conv.3.global_avg_pool.1.weight": (512, 512, 1, 1),
    "backbone.height_net.height_conv.4.weight": (512, 128, 3, 3),
    "backbone.height_net.height_conv.4.conv_offset.weight": (18, 512, 3, 3),
    "backbone.height_net.height_layer.weight": (90, 512, 1, 1),
    "backbone.height_net.context_conv.weight": (80, 512, 1, 1),
    "backbone.voxel_size": (3,), "backbone.voxel_coord": (3,), "backbone.voxel_num": (3,),
    "head.trunk.conv1.weight": (160, 80, 7, 7),
    "head.trunk.layer3.0.downsample.0.weight": (640, 320, 1, 1),
    "head.neck.deblocks.0.0.weight": (80, 64, 1, 1),
    "head.neck.deblocks.3.0.weight": (640, 64, 8, 8),
    "head.shared_conv.conv.weight": (64, 256, 3, 3),
    "head.task_heads.5.heatmap.1.weight": (2, 64, 3, 3),
    "head.task_heads.0.vel.1.bias": (2,),
}


def check_released(sd, full, preset):
    want = EXPECTED_ENTRIES[full["img_depth"]]
    assert len(sd) == want, f"{len(sd)} state-dict entries, released {preset} has {want}"
    for k, s in SPOT_SHAPES.items():
        assert tuple(sd[k].shape) == s, f"{k}: {tuple(sd[k].shape)} != released {s}"
    if full["img_depth"] == 101:
        assert tuple(sd["backbone.img_backbone.layer3.22.conv3.weight"].shape) == (1024, 256, 1, 1)
    else:
        assert "backbone.img_backbone.layer3.6.conv1.weight" not in sd
    D, fh, fw = int(full["d_bound"][2]), full["final_h"] // 16, full["final_w"] // 16
    assert tuple(sd["backbone.frustum"].shape) == (D, fh, fw, 4)
    assert sd["backbone.voxel_num"].dtype == torch.int64


def released(a):
    """Both released configs at their released resolution: entry counts, shapes (frustum too)."""
    for preset in sorted(bm.PRESETS):
        full = bm.make_config({"preset": preset})
        sd = bm.BEVHeight(full).state_dict()
        check_released(sd, full, preset)
        assert tuple(sd["backbone.frustum"].shape) == (90, 54, 96, 4)
        n = int(sd["backbone.voxel_num"][0])
        assert sd["backbone.voxel_num"].tolist() == [n, n, 1] and n == {"r101_256x256": 256, "r50_128x128": 128}[preset]
        print(f"{preset}: {len(sd)} entries with the released names and shapes")


def make_ckpt(a):
    cfg = dict(json.loads(a.config), preset=a.preset)
    full = bm.make_config(cfg)
    model = bm.randomize_(bm.BEVHeight(full), a.seed).eval()
    if a.calibrate:
        with torch.no_grad():
            gbev.calibrate_(model, full, camera_cfg(a.camera), 1, a.seed)
    sd = model.state_dict()
    if not a.any_shape:
        check_released(sd, full, a.preset)
    ck = {"epoch": 0, "global_step": 0, "pytorch-lightning_version": "1.5.10",
          "state_dict": {"model." + k: v.clone() for k, v in sd.items()}}
    torch.save(ck, a.out)
    print(f"{a.out}: {len(sd)} entries, {sum(v.numel() for v in model.parameters()) / 1e6:.2f} M parameters")


def verify(a):
    sd = export_bev.read_checkpoint(a.ckpt)
    t, meta = st.load(a.weights)
    assert meta.get("graph") == "bevheight", f"metadata graph {meta.get('graph')!r}"
    cfg = json.loads(meta["config"])
    assert set(t) == set(sd), f"names differ: {sorted(set(t) ^ set(sd))[:5]}"
    for k, v in sd.items():
        w = torch.from_numpy(t[k])
        if v.dim() == 0 and tuple(w.shape) == (1,):
            w = w.reshape(())  # st.save stores 0-d tensors (num_batches_tracked) as [1]
        assert tuple(w.shape) == tuple(v.shape), f"{k}: shape {tuple(w.shape)} != {tuple(v.shape)}"
        assert w.dtype == v.dtype, f"{k}: dtype {w.dtype} != {v.dtype}"
        assert torch.equal(w, v), f"{k}: values differ"
    bm.BEVHeight(bm.make_config(cfg)).load_state_dict(
        {k: torch.from_numpy(v).reshape(sd[k].shape) for k, v in t.items()}, strict=True)
    print(f"{a.weights}: {len(t)} tensors = checkpoint entries; config rebuilds the model (strict)")


def camera_cfg(js):
    c = {k: gbev.SMALL[k] for k in gbev.CAMERA_KEYS}
    c.update(json.loads(js))
    return c


def golden(a):
    model, full = export_bev.build(a.ckpt, json.loads(a.config))
    t, meta = st.load(a.weights)
    with torch.no_grad():
        mats = gbev.synthetic_camera(camera_cfg(a.camera), (full["final_h"], full["final_w"]), a.batch)
        g = torch.Generator().manual_seed(a.seed)
        img = torch.randn(a.batch, 3, full["final_h"], full["final_w"], generator=g)
        geom = bm.geometry(model.backbone.frustum, mats)
        outs = gbev.reference_outputs(model, full, img, mats, geom)
    tensors = dict(t)
    tensors.update({"in/img": img, "in/cam_vec": bm.camera_vector(mats), "in/geom_xyz": geom[0, 0].contiguous()})
    tensors.update({"out/" + k: v for k, v in outs.items()})
    st.save(a.out, tensors, {"graph": "bevheight", "config": meta["config"], "input_shape":
                             ",".join(map(str, img.shape)), "seed": str(a.seed), "tolerance": json.dumps(gbev.NET_TOL)})
    print(f"{a.out}: {len(outs)} reference outputs, {int(outs['boxes0'].shape[0])} boxes in sample 0")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("ckpt")
    p.add_argument("--preset", required=True, choices=sorted(bm.PRESETS))
    p.add_argument("--config", default="{}")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--any-shape", action="store_true", help="skip the released-shape asserts (small test configs)")
    p.add_argument("--calibrate", action="store_true", help="BN1d stats / head scales for --camera (runs the model once)")
    p.add_argument("--camera", default="{}", help="synthetic camera keys (graphs/bev.py CAMERA_KEYS)")
    p.add_argument("--out", required=True)
    sub.add_parser("released")
    p = sub.add_parser("verify")
    p.add_argument("--ckpt", required=True)
    p.add_argument("--weights", required=True)
    p = sub.add_parser("golden")
    p.add_argument("--ckpt", required=True)
    p.add_argument("--weights", required=True)
    p.add_argument("--config", default="{}", help="the --config given to export.py")
    p.add_argument("--camera", default="{}", help="synthetic camera keys (graphs/bev.py CAMERA_KEYS)")
    p.add_argument("--batch", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True)
    a = ap.parse_args()
    torch.set_num_threads(max(1, min(2, os.cpu_count() or 1)))
    {"ckpt": make_ckpt, "released": released, "verify": verify, "golden": golden}[a.cmd](a)


if __name__ == "__main__":
    main()
