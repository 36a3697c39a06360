"""Exports the SAME torchvision ResNet weights (random init, fixed seed, eval mode, BN statistics
randomised so the BN folding is exercised) once per depth, for every runner of bench/compare:
  <out>/resnet<D>.safetensors   torchvision state-dict names, no fc (the engine's layers/resnet.h)
  <out>/resnet<D>.pt            the same state dict for PyTorch
  <out>/resnet<D>_<H>x<W>.onnx  the same network up to layer4 (C5), fixed input shape, for ORT
  <out>/input_<H>x<W>.f32       the input [1, 3, H, W], raw float32, shared by all runners
Usage: export.py OUT_DIR DEPTHS SIZES   e.g.  export.py /tmp/cmp 18,50,101 224x224,864x1536"""
import os
import sys

import numpy as np
import torch
import torchvision

from p3d_ref import st


def build(depth, seed=0):
    torch.manual_seed(seed + depth)
    m = getattr(torchvision.models, f"resnet{depth}")(weights=None)
    g = torch.Generator().manual_seed(1000 + depth)
    for mod in m.modules():
        if isinstance(mod, torch.nn.BatchNorm2d):
            c = mod.num_features
            mod.weight.data = 0.5 + 0.5 * torch.rand(c, generator=g)
            mod.bias.data = 0.1 * torch.randn(c, generator=g)
            mod.running_mean.data = 0.1 * torch.randn(c, generator=g)
            mod.running_var.data = 0.5 + torch.rand(c, generator=g)
    return m.eval()


def trunk(m):
    """C5 features: everything but avgpool and fc."""
    return torch.nn.Sequential(*list(m.children())[:-2]).eval()


def main():
    out, depths, sizes = sys.argv[1], [int(d) for d in sys.argv[2].split(",")], sys.argv[3].split(",")
    os.makedirs(out, exist_ok=True)
    for sz in sizes:
        h, w = (int(v) for v in sz.split("x"))
        p = os.path.join(out, f"input_{h}x{w}.f32")
        if not os.path.exists(p):
            x = torch.Generator().manual_seed(h * 10000 + w)
            torch.rand(1, 3, h, w, generator=x).mul_(2).sub_(1).numpy().astype(np.float32).tofile(p)
    for d in depths:
        m = build(d)
        sd = {k: v for k, v in m.state_dict().items() if not k.startswith("fc.")}
        sp = os.path.join(out, f"resnet{d}.safetensors")
        if not os.path.exists(sp):
            st.save(sp, sd)
            torch.save(sd, os.path.join(out, f"resnet{d}.pt"))
        t = trunk(m)
        for sz in sizes:
            h, w = (int(v) for v in sz.split("x"))
            op = os.path.join(out, f"resnet{d}_{h}x{w}.onnx")
            if not os.path.exists(op):
                with torch.inference_mode():
                    torch.onnx.export(t, torch.zeros(1, 3, h, w), op, input_names=["x"], output_names=["c5"],
                                      opset_version=13, do_constant_folding=True)
        print(f"exported resnet{d}", flush=True)


if __name__ == "__main__":
    main()
