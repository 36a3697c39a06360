"""Exports the parts of bev_parts.py for bench/compare/bev.sh, once per model directory:
  DIR/weights.safetensors, DIR/inputs.safetensors  bench_bev_ref.py / bench_pro3d_ref.py prepare
                                                   (random seeded weights in the engine's format)
  DIR/<part>.onnx      opset 17 (torch 1.13's last); height_net: the DCN as ONNX DeformConv, the
                       model's opset import raised to 19 (DeformConv-19; no op of the graph changed
                       meaning between 17 and 19: checked below)
  DIR/ref_<name>.f32   the reference chain's tensors (frame inputs, every part's inputs / outputs),
                       raw float32: what ORT is fed per part and what every peer is compared with
  DIR/parts.json       {part: {onnx, inputs [[name, shape]], outputs [[name, shape]]}}, frame K
Usage: bev_export.py KIND DIR [K]   KIND = bevheight | pro3d, K = prompts (pro3d, default 10)"""
import json
import os
import subprocess
import sys
import warnings
warnings.filterwarnings("ignore", category=FutureWarning)

import numpy as np
import onnx
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bev_parts as P  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
FORMAT = 2  # bumped when a part's graph changes: an older DIR/parts.json is re-exported
# ops whose opset-18 form moved an attribute to an input (a graph of opset 17 using them would
# mean something else under opset 19)
CHANGED_18 = {"ReduceMean", "ReduceMax", "ReduceMin", "ReduceProd", "ReduceL1", "ReduceL2", "ReduceLogSum",
              "ReduceLogSumExp", "ReduceSumSquare"}


def raise_opset(path):
    m = onnx.load(path)
    bad = sorted({n.op_type for n in m.graph.node if n.op_type in CHANGED_18})
    if bad:
        raise SystemExit(f"{path}: ops {bad} differ between opset 17 and 19; cannot raise the opset")
    for n in m.graph.node:
        if n.domain == "p3d" and n.op_type == "DeformConv":
            n.domain = ""
    left = sorted({n.domain for n in m.graph.node if n.domain not in ("", "ai.onnx")})
    if left:
        raise SystemExit(f"{path}: ops of domains {left} left")
    keep = [o for o in m.opset_import if o.domain in ("", "ai.onnx")]
    del m.opset_import[:]
    m.opset_import.extend(keep)
    for o in m.opset_import:
        o.version = 19
    m.ir_version = 9
    onnx.save(m, path)


def main():
    kind, d = sys.argv[1], sys.argv[2]
    k = int(sys.argv[3]) if len(sys.argv) > 3 else 10
    if kind not in P.PARTS:
        raise SystemExit(f"bev_export.py: KIND must be one of {sorted(P.PARTS)}")
    man = os.path.join(d, "parts.json")
    if os.path.exists(man):
        old = json.load(open(man))
        if old.get("K") == k and old.get("format") == FORMAT:
            return
    if not os.path.exists(os.path.join(d, "inputs.safetensors")):
        ref = "bench_bev_ref.py" if kind == "bevheight" else "bench_pro3d_ref.py"
        subprocess.run([sys.executable, os.path.join(HERE, "..", ref), "prepare", "--dir", d], check=True)
    warnings.filterwarnings("ignore", category=torch.jit.TracerWarning)
    warnings.filterwarnings("ignore", message="The shape inference of")
    torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "2")))
    model, cfg, inp = P.load(kind, d)
    parts, frame = P.parts(kind, model, cfg, inp, k)
    t = dict(frame)
    out = {"K": k, "kind": kind, "format": FORMAT, "parts": {}}
    with torch.no_grad():
        for name in P.PARTS[kind]:
            mod, fn, ins, outs = parts[name]
            op = os.path.join(d, f"{name}.onnx")
            have = [os.path.join(d, f"ref_{o}.f32") for o in outs]
            if os.path.exists(op) and all(os.path.exists(h) for h in have) and os.path.exists(man + ".partial"):
                prev = json.load(open(man + ".partial"))
                part = prev["parts"].get(name) if prev.get("K") == k and prev.get("format") == FORMAT else None
                if part:  # an earlier, interrupted export: reuse this part
                    for (o, shape), h in zip(part["outputs"], have):
                        t[o] = torch.from_numpy(np.fromfile(h, dtype=np.float32).reshape(shape))
                    out["parts"][name] = part
                    continue
            res = fn(t)
            t.update(zip(outs, res))
            for o in outs:
                t[o].float().contiguous().numpy().tofile(os.path.join(d, f"ref_{o}.f32"))
            torch.onnx.export(mod, tuple(t[i] for i in ins), op + ".tmp", input_names=ins, output_names=outs,
                              opset_version=17, do_constant_folding=True)
            if name == "height_net":
                raise_opset(op + ".tmp")
            os.replace(op + ".tmp", op)
            out["parts"][name] = {"onnx": op, "inputs": [[i, list(t[i].shape)] for i in ins],
                                  "outputs": [[o, list(t[o].shape)] for o in outs]}
            with open(man + ".partial", "w") as f:
                json.dump(out, f)
            print(f"exported {kind} {name}: {ins} -> {outs}", flush=True)
    for n, v in t.items():
        v.float().contiguous().numpy().tofile(os.path.join(d, f"ref_{n}.f32"))
    with open(man, "w") as f:
        json.dump(out, f)
    os.remove(man + ".partial")


if __name__ == "__main__":
    main()
