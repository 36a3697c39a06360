"""The parts of the BEVHeight / Pro3D 3D branch that bench/compare/bev.sh times in the engine,
ONNX Runtime and PyTorch (docs/perf.md "BEVHeight / Pro3D 3D branch vs ONNX Runtime"). Shared by
bev_export.py (ONNX export + the reference chain's part inputs / outputs) and run_torch_bev.py
(PyTorch timing).

A part = a torch callable over named float32 tensors -> named float32 tensors, the reference's
own modules (p3d_ref.bev_model / pro3d_model), unmodified, except where a graph form is needed:
  image       img [1, 3|6, H, W] -> neck [1, 512, fH, fW]       (img_backbone + img_neck)
  fusion      neck, boxes [K, 4], classes [K] -> fused           (Pro3D: prompt encoder + dense PE +
              the two-way block; class ids as float, cast in the graph, no range check)
  height_net  neck|fused, cam [1, 27] -> logits [1, D, fH, fW], context [1, C, fH, fW]
              (the DCN: torchvision.ops.deform_conv2d, exported as ONNX DeformConv, opset 19)
  lift_pool   logits, context -> bev [1, C, Y, X]: softmax over bins, outer product, sum pooling
              of the fixed camera's frustum points (cells precomputed once, as engine and
              reference do); PyTorch times bev_geom.lift_and_pool (index_add_), the graph uses
              ONNX ScatterElements (reduction add) over the same cells
  bev_head    bev -> task{t}.{reg,height,dim,rot,vel,heatmap} (BEVHeight: trunk + BEV FPN +
              CenterHead; Pro3D: bev_encoder + shared conv + heads)
ENGINE_STAGES maps a part to the engine profiler's stages it sums."""
import json
import os

import numpy as np
import torch
import torchvision
from torch.onnx import symbolic_helper

from p3d_ref import bev_geom, st
from p3d_ref import bev_model as bm
from p3d_ref import pro3d_model as pm
from p3d_ref.graphs import bev as gbev

DAIR_CAMERA = {"cam_height": 6.0, "cam_pitch_deg": 12.0, "cam_yaw_deg": 3.0, "focal": 2180.0, "orig_scale": 1.25}
BRANCHES = ["reg", "height", "dim", "rot", "vel", "heatmap"]
PARTS = {"bevheight": ["image", "height_net", "lift_pool", "bev_head"],
         "pro3d": ["image", "fusion", "height_net", "lift_pool", "bev_head"]}
ENGINE_STAGES = {"image": ["bev.img_backbone", "bev.img_neck"], "fusion": ["pro3d.fusion"],
                 "height_net": ["bev.height_net"], "lift_pool": ["bev.lift_pool"],
                 "bev_head": {"bevheight": ["bev.trunk", "bev.bev_neck", "bev.head"],
                              "pro3d": ["pro3d.bev_encoder", "bev.head"]}}


def engine_stages(kind, part):
    s = ENGINE_STAGES[part]
    return s[kind] if isinstance(s, dict) else s


def load(kind, d):
    """(model, cfg, frame dict) from a bench_bev_ref.py / bench_pro3d_ref.py prepare directory."""
    ts, meta = st.load(os.path.join(d, "weights.safetensors"))
    cfg = json.loads(meta["config"])
    model = (bm.BEVHeight(cfg) if kind == "bevheight" else pm.Pro3D(cfg)).eval()
    sd = model.state_dict()
    model.load_state_dict({k: torch.from_numpy(np.array(v)).reshape(sd[k].shape) for k, v in ts.items()}, strict=True)
    inp = {k: torch.from_numpy(np.array(v)) for k, v in st.load(os.path.join(d, "inputs.safetensors"))[0].items()}
    return model, cfg, inp


def cells(model, geom_xyz):
    """Flattened frustum-point index (d, h, w) and BEV cell y * X + x of every point inside the grid."""
    bb = model.backbone
    ids = bev_geom.voxel_ids(geom_xyz[None, None], bb.voxel_size, bb.voxel_coord).reshape(-1, 3).long()
    X, Y, Z = [int(v) for v in bb.voxel_num]
    keep = (ids[:, 0] >= 0) & (ids[:, 0] < X) & (ids[:, 1] >= 0) & (ids[:, 1] < Y) & (ids[:, 2] >= 0) & (ids[:, 2] < Z)
    pts = torch.nonzero(keep)[:, 0]
    return pts, ids[pts, 1] * X + ids[pts, 0], (X, Y)


class _ScatterAddRows(torch.autograd.Function):
    """out[cell[i]] += vals[i] over rows of a zero [n, C] table; exported as ONNX ScatterElements
    (axis 0, reduction add, opset 16) with the [P, 1] index expanded to [P, C] in the graph.
    Not ScatterND (reduction add), which needs no expanded index: with it onnxruntime 1.31.1
    loses sums into shared cells at 2 intra-op threads (wrong, run-to-run different BEV maps;
    exact at 1 thread; docs/perf.md)."""

    @staticmethod
    def forward(ctx, vals, cell, n):
        return torch.zeros(n, vals.shape[1], dtype=vals.dtype).index_add_(0, cell[:, 0], vals)

    @staticmethod
    def symbolic(g, vals, cell, n):
        shape = g.op("Concat", g.op("Constant", value_t=torch.tensor([n], dtype=torch.int64)),
                     g.op("Slice", g.op("Shape", vals), g.op("Constant", value_t=torch.tensor([1])),
                          g.op("Constant", value_t=torch.tensor([2]))), axis_i=0)
        table = g.op("ConstantOfShape", shape, value_t=torch.tensor([0.0]))
        index = g.op("Expand", cell, g.op("Shape", vals))
        return g.op("ScatterElements", table, index, vals, axis_i=0, reduction_s="add")


class LiftPoolGraph(torch.nn.Module):
    """lift_pool as a graph: softmax, outer product [D*fH*fW, C], gather of the points inside,
    rows summed into [Y*X, C] (same cells and sums as bev_geom.voxel_pooling, other order)."""

    def __init__(self, pts, cell, xy):
        super().__init__()
        self.register_buffer("pts", pts)
        self.register_buffer("cell", cell[:, None].contiguous())
        self.X, self.Y = xy

    def forward(self, logits, context):
        prob = logits.softmax(1)
        C = context.shape[1]
        feat = prob[0].unsqueeze(-1) * context[0].permute(1, 2, 0).unsqueeze(0)  # [D, fH, fW, C]
        vals = feat.reshape(-1, C).index_select(0, self.pts)
        out = _ScatterAddRows.apply(vals, self.cell, self.Y * self.X)
        return out.reshape(1, self.Y, self.X, C).permute(0, 3, 1, 2)


class FusionGraph(torch.nn.Module):
    """Pro3D's prompt encoder + dense PE + two-way fusion (joint mode) on one frame."""

    def __init__(self, model):
        super().__init__()
        self.m = model

    def forward(self, neck, boxes, classes):
        pe = self.m.prompt_encoder
        k = boxes.shape[0]
        c = boxes.reshape(k, 2, 2)
        if pe.half_pixel:
            c = c + 0.5
        u = c / torch.tensor([pe.final_hw[1], pe.final_hw[0]], dtype=torch.float32)
        corners = pe.encode(u) + pe.corner_embed.weight[None]
        ids = torch.round(classes).long()
        cls = pe.class_embed.weight[ids] if pe.class_token == "embed" else (ids.float() + 1)[:, None] * torch.ones(
            1, corners.shape[-1])
        tokens = torch.cat([corners, cls[:, None]], 1).reshape(3 * k, corners.shape[-1])
        dense = pe.dense_pe(neck.shape[2], neck.shape[3])
        return self.m.fusion(neck, dense, tokens[None])


class Split(torch.nn.Module):
    """HeightNet -> (logits, context)."""

    def __init__(self, hn, D, C):
        super().__init__()
        self.hn, self.D, self.C = hn, D, C

    def forward(self, x, cam):
        out = self.hn(x, cam)
        return out[:, :self.D], out[:, self.D:self.D + self.C]


class Image(torch.nn.Module):
    def __init__(self, bb):
        super().__init__()
        self.bb = bb

    def forward(self, img):
        return self.bb.img_neck(self.bb.img_backbone(img))


class Head(torch.nn.Module):
    def __init__(self, head):
        super().__init__()
        self.head = head

    def forward(self, bev):
        return tuple(p[b] for p in self.head(bev) for b in BRANCHES)


def head_names(cfg):
    return [f"task{t}.{b}" for t in range(len(cfg["tasks"])) for b in BRANCHES]


def parts(kind, model, cfg, inp, k=10):
    """{part: (module for export, torch timing fn(tensors) -> tuple, input names, output names)} and the
    frame's tensors {name: tensor} (img, cam, boxes, classes)."""
    bb = model.backbone
    frame = {"cam": inp["in/cam_vec"]}
    if kind == "pro3d":
        frame["img"] = torch.cat([inp["in/img"], inp["in/prior"]], 1)
        frame["boxes"], frame["classes"] = inp["in/prompt_boxes"][:k].contiguous(), inp["in/prompt_classes"][:k]
    else:
        frame["img"] = inp["in/img"]
    pts, cell, xy = cells(model, inp["in/geom_xyz"])
    ids = bev_geom.voxel_ids(inp["in/geom_xyz"][None, None], bb.voxel_size, bb.voxel_coord)
    lp = LiftPoolGraph(pts, cell, xy)
    img_m, hn_m, head_m = Image(bb), Split(bb.height_net, bb.D, bb.C), Head(model.head)
    hn_in = "fused" if kind == "pro3d" else "neck"
    out = {
        "image": (img_m, lambda t: (img_m(t["img"]),), ["img"], ["neck"]),
        "height_net": (hn_m, lambda t: hn_m(t[hn_in], t["cam"]), [hn_in, "cam"], ["logits", "context"]),
        "lift_pool": (lp, lambda t: (bev_geom.lift_and_pool(t["logits"].softmax(1), t["context"], ids, bb.voxel_num),),
                      ["logits", "context"], ["bev"]),
        "bev_head": (head_m, lambda t: head_m(t["bev"]), ["bev"], head_names(cfg)),
    }
    if kind == "pro3d":
        fu = FusionGraph(model)
        # the reference's own path: prompt encoder (with its class-id check) + fuse
        out["fusion"] = (fu, lambda t: (model.fusion.fuse(t["neck"], model.prompt_encoder.dense_pe(
            t["neck"].shape[2], t["neck"].shape[3]), model.prompt_encoder(t["boxes"], t["classes"]), "joint"),),
            ["neck", "boxes", "classes"], ["fused"])
    for m in (img_m, hn_m, head_m, lp) + ((out["fusion"][0],) if kind == "pro3d" else ()):
        m.eval()  # export restores a module's mode recursively: every wrapper must be in eval
    return out, frame


@symbolic_helper.parse_args("v", "v", "v", "v", "v", "i", "i", "i", "i", "i", "i", "i", "i", "b")
def _deform_conv2d(g, x, weight, offset, mask, bias, sh, sw, ph, pw, dh, dw, groups, offset_groups, use_mask):
    """torchvision::deform_conv2d -> DeformConv (no mask: DCNv1), emitted in a private domain so
    that torch's opset-17 checker accepts it; bev_export.py moves it to ONNX's DeformConv-19."""
    if use_mask:
        raise RuntimeError("DCNv2 (mask) is not exported here")
    return g.op("p3d::DeformConv", x, weight, offset, bias, group_i=groups, offset_group_i=offset_groups,
                pads_i=[ph, pw, ph, pw], strides_i=[sh, sw], dilations_i=[dh, dw])


torch.onnx.register_custom_op_symbolic("torchvision::deform_conv2d", _deform_conv2d, 17)
_ = torchvision  # the torchvision ops must be registered before the export
_ = gbev
