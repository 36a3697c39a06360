"""Exports the SAME random-weight DINO (bench/bench_dino_ref.py's build(): dino.random_init(seed),
input normal(seed + 1)) once per size, for every runner of bench/compare/dino.sh:
  <out>/<tag>.safetensors            engine weights file (bench_dino_ref.write: the state dict verbatim)
  <out>/<tag>_<H>x<W>.onnx           the unmodified reference forward (p3d_ref/dino.py DINO.forward,
                                     grid_sample MSDeformAttn), opset 16, fixed input shape; outputs
                                     logits [1, Q, C], boxes [1, Q, 4] (last decoder layer), scores
                                     [1, N] (enc_class_max: the two-stage top-k's scores, read from
                                     the forward's taps) and topk [1, Q] (the selection, int64)
  <out>/<tag>_input_<H>x<W>.f32      the input [1, 3, H, W], raw float32, shared by all runners
tag = "dino" for the default config (R50 4-scale) and seed 0, else "dino_<8 hex of config and seed>".
Usage: dino_export.py OUT_DIR SIZES [CONFIG_JSON] [SEED]   e.g.  dino_export.py /tmp/cmp 864x1536"""
import hashlib
import json
import os
import sys
import warnings

import numpy as np
import torch

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from bench_dino_ref import build, write  # noqa: E402


def tag_of(cfg_json, seed=0):
    cfg = json.loads(cfg_json)
    if not cfg and int(seed) == 0:
        return "dino"
    return "dino_" + hashlib.md5((json.dumps(cfg, sort_keys=True) + f"/{int(seed)}").encode()).hexdigest()[:8]


class Export(torch.nn.Module):
    """DINO.forward as it is, plus two of its taps (the encoder scores and the top-k selection)."""

    def __init__(self, m):
        super().__init__()
        self.m = m

    def forward(self, x):
        taps = {}
        logits, boxes = self.m(x, taps=taps)
        return logits, boxes, taps["enc_class_max"], taps["topk_idx"]


def main():
    out, sizes = sys.argv[1], sys.argv[2].split(",")
    cfg_json = sys.argv[3] if len(sys.argv) > 3 else "{}"
    seed = int(sys.argv[4]) if len(sys.argv) > 4 else 0
    tag = tag_of(cfg_json, seed)
    warnings.filterwarnings("ignore", category=torch.jit.TracerWarning)
    warnings.filterwarnings("ignore", message="The shape inference of prim::Constant")
    os.makedirs(out, exist_ok=True)
    for sz in sizes:
        h, w = (int(v) for v in sz.split("x"))
        wp = os.path.join(out, f"{tag}.safetensors")
        xp = os.path.join(out, f"{tag}_input_{h}x{w}.f32")
        op = os.path.join(out, f"{tag}_{h}x{w}.onnx")
        if os.path.exists(wp) and os.path.exists(xp) and os.path.exists(op):
            continue
        model, x = build(json.loads(cfg_json), seed, h, w)  # same weights at every size (seeded)
        if not os.path.exists(wp):
            img = os.path.join(out, f"{tag}_image_{h}x{w}.safetensors")
            write(model, x, wp, img)
            os.remove(img)  # the runners share the raw input below
        x.numpy().astype(np.float32).tofile(xp)
        if not os.path.exists(op):
            with torch.no_grad():
                torch.onnx.export(Export(model), x, op + ".tmp", input_names=["x"],
                                  output_names=["logits", "boxes", "scores", "topk"], opset_version=16,
                                  do_constant_folding=True)
            os.replace(op + ".tmp", op)
        print(f"exported {tag} {h}x{w}", flush=True)


if __name__ == "__main__":
    main()
