"""Plain-PyTorch Pro3D 3D branch (docs/pro3d.md is the contract): BEVHeight's network with a
6-channel stem (frame + scene prior), 2D detections encoded as prompt tokens and fused into the
stride-16 image map by one SAM two-way attention block, a single-conv BEV encoder and a CenterHead
with functionality-grouped tasks.

BEVHeight's modules (ResNet, SECONDFPN, HeightNet, CenterHead branches, LSSFPN's lift + voxel
pooling) come from p3d_ref.bev_model, geometry / decoding / box projection from p3d_ref.bev_geom,
SAM's Attention and Fourier features from p3d_ref.attention. Module paths are the state-dict names
of docs/pro3d.md."""
import copy

import numpy as np
import torch
import torch.nn as nn

from p3d_ref import attention as A
from p3d_ref import bev_geom
from p3d_ref import bev_model as bm

DAIR_CLASSES = ["car", "truck", "van", "bus", "pedestrian", "cyclist", "tricyclist", "motorcyclist", "barrowlist"]
FUNCTION_TASKS = [["vehicle"], ["cyclist"], ["pedestrian"]]
APPEARANCE_TASKS = [["car", "van"], ["truck", "bus"], ["cyclist", "tricyclist", "motorcyclist", "barrowlist"],
                    ["pedestrian"]]
APPEARANCE_GROUPS = {c: [c] for t in APPEARANCE_TASKS for c in t}  # with tasks = APPEARANCE_TASKS
FUNCTION_GROUPS = {"vehicle": ["car", "van", "truck", "bus"],
                   "cyclist": ["cyclist", "tricyclist", "motorcyclist", "barrowlist"],
                   "pedestrian": ["pedestrian"]}

# The Pro3D keys of docs/pro3d.md with their defaults ("tasks" is a BEVHeight key, overridden).
PRO3D_KEYS = {
    "use_prior": True, "prompt_classes": DAIR_CLASSES, "prompt_pe": "fourier", "prompt_half_pixel": True,
    "class_token": "embed", "fusion_heads": 8, "fusion_downsample": 2, "fusion_mlp": 2048,
    "fusion_mode": "joint", "bev_encoder": "single_conv", "bev_conv_out": 64, "class_groups": FUNCTION_GROUPS,
    "link_iou": 0.3,
}
# BEVHeight's DAIR R101 config with the functionality tasks (circle-NMS radii of BEVHeight's car,
# motorcycle/bicycle and pedestrian tasks).
PRO3D_R101 = dict(copy.deepcopy(bm.R101_256), **copy.deepcopy(PRO3D_KEYS), tasks=FUNCTION_TASKS,
                  min_radius=[4, 0.85, 0.175])
# Tiny config for the goldens: R18 width 8, 64x128 input (4x8 map), d = 64, 16x16 BEV grid.
PRO3D_TINY = dict(copy.deepcopy(PRO3D_R101), img_depth=18, img_base_width=8, img_neck_out=16, final_h=64,
                  final_w=128, x_bound=[0.0, 51.2, 3.2], y_bound=[-25.6, 25.6, 3.2], d_bound=[-2.0, 0.0, 12],
                  height_mid=16, context_channels=8, dcn_groups=4, bev_base=8, bev_neck_out=8, share_conv=8,
                  head_conv=8, coder_voxel_size=[0.8, 0.8], pc_range_xy=[0.0, -25.6],
                  post_center_range=[0.0, -35.6, -10.0, 61.2, 35.6, 10.0], max_num=60, post_max_size=20,
                  fusion_heads=2, fusion_mlp=32, bev_conv_out=8)
PRESETS = {"pro3d_r101": PRO3D_R101, "pro3d_tiny": PRO3D_TINY}
ENUMS = {"prompt_pe": ("fourier", "linear"), "class_token": ("embed", "id"), "fusion_mode": ("joint", "per_prompt"),
         "bev_encoder": ("single_conv", "resnet_fpn")}


def embed_dim(cfg):
    """d = 4 * img_neck_out (the SECONDFPN's concatenated channels)."""
    return cfg["img_neck_out"] * len(cfg["img_neck_strides"])


def head_classes(cfg):
    """Head label names in global label order (tasks flattened)."""
    return [c for t in cfg["tasks"] for c in t]


def group_labels(cfg):
    """Per prompt class index: the global head label of its group (class_groups)."""
    names = head_classes(cfg)
    out = []
    for c in cfg["prompt_classes"]:
        g = [name for name, members in cfg["class_groups"].items() if c in members]
        out.append(names.index(g[0]))
    return out


def check_config(cfg):
    """Raises ValueError("config key 'k': ...") for a Pro3D value the graph cannot run."""
    def bad(k, msg):
        raise ValueError(f"config key '{k}': {msg}")

    for k, vals in ENUMS.items():
        if cfg[k] not in vals:
            bad(k, f"{cfg[k]!r} is not one of {list(vals)}")
    for k in ("use_prior", "prompt_half_pixel"):
        if not isinstance(cfg[k], bool):
            bad(k, "must be true or false")
    d = embed_dim(cfg)
    if cfg["prompt_pe"] == "fourier" and d % 2:
        bad("img_neck_out", f"d = {d} must be even for Fourier features")
    for k in ("fusion_heads", "fusion_downsample", "fusion_mlp", "bev_conv_out"):
        if not isinstance(cfg[k], int) or isinstance(cfg[k], bool) or cfg[k] < 1:
            bad(k, f"{cfg[k]!r} is not a positive integer")
    if d % cfg["fusion_downsample"] or d % cfg["fusion_heads"] or (d // cfg["fusion_downsample"]) % cfg["fusion_heads"]:
        bad("fusion_heads", f"d = {d} and d / fusion_downsample must be multiples of the heads")
    pc = cfg["prompt_classes"]
    if not pc or len(set(pc)) != len(pc):
        bad("prompt_classes", "must be a non-empty list of distinct names")
    names = head_classes(cfg)
    if len(set(names)) != len(names):
        bad("tasks", "a class name appears twice")
    if len(cfg["min_radius"]) != len(cfg["tasks"]):
        bad("min_radius", f"needs one radius per task ({len(cfg['tasks'])})")
    if not isinstance(cfg["class_groups"], dict):
        bad("class_groups", "must be an object group -> [prompt classes]")
    for name, members in cfg["class_groups"].items():
        if name not in names:
            bad("class_groups", f"group '{name}' is not a head class of 'tasks' {names}")
        for c in members:
            if c not in pc:
                bad("class_groups", f"'{c}' of group '{name}' is not a prompt class")
    for c in pc:
        n = sum(c in m for m in cfg["class_groups"].values())
        if n != 1:
            bad("class_groups", f"prompt class '{c}' is in {n} groups (needs exactly 1)")
    if not 0.0 <= float(cfg["link_iou"]) <= 1.0:
        bad("link_iou", "must lie in [0, 1]")


def make_config(cfg=None):
    """Preset (key "preset", default pro3d_r101) with the given keys merged over it; every
    BevHeightConfig key plus PRO3D_KEYS. Raises ValueError naming a bad key."""
    out = bm.make_config(cfg, PRESETS, "pro3d_r101")
    check_config(out)
    return out


# ---------------------------------------------------------------------------------------------
# Prompt encoder (SAM prompt_encoder.py _embed_boxes + a class token)

class PromptEncoder(nn.Module):
    def __init__(self, d, num_classes, final_hw, pe="fourier", half_pixel=True, class_token="embed"):
        super().__init__()
        self.pe, self.half_pixel, self.class_token, self.final_hw = pe, half_pixel, class_token, final_hw
        self.register_buffer("pe_gaussian", torch.randn(2, d // 2 if pe == "fourier" else d))
        self.corner_embed = nn.Embedding(2, d)
        self.num_classes = num_classes
        if class_token == "embed":
            self.class_embed = nn.Embedding(num_classes, d)

    def encode(self, u):
        """u (..., 2) = (x, y) in [0, 1] -> (..., d): fourier [sin | cos] of 2pi(2u-1)G, linear (2u-1)G."""
        if self.pe == "fourier":
            return A.fourier_features(u, self.pe_gaussian)
        return (2 * u - 1) @ self.pe_gaussian

    def dense_pe(self, h, w):
        """Image PE on the h x w grid of pixel centres: [1, d, h, w]."""
        return self.encode(A.pixel_centre_grid(h, w)).permute(2, 0, 1)[None]

    def forward(self, boxes, classes):
        """boxes [K, 4] xyxy network-input pixels, classes [K] (integer-valued) -> tokens [3K, d]
        (per prompt: corner0, corner1, class)."""
        ids = class_ids(classes, self.num_classes)
        k = boxes.shape[0]
        c = boxes.reshape(k, 2, 2).float()
        if self.half_pixel:
            c = c + 0.5
        u = c / torch.tensor([self.final_hw[1], self.final_hw[0]], dtype=torch.float32)
        corners = self.encode(u) + self.corner_embed.weight[None]             # [K, 2, d]
        if self.class_token == "embed":
            cls = self.class_embed.weight[ids]
        else:
            cls = (ids.float() + 1)[:, None] * torch.ones(1, corners.shape[-1])
        return torch.cat([corners, cls[:, None]], 1).reshape(3 * k, corners.shape[-1])


def class_ids(classes, num_classes):
    """Float or integer class tensor -> int64 indices; each must be an integer in [0, num_classes)."""
    ids = torch.round(classes.double()).long()
    if classes.numel() and (not torch.equal(ids.double(), classes.double()) or ids.min() < 0 or ids.max() >= num_classes):
        raise ValueError(f"prompt classes must be integers in [0, {num_classes}), got {classes.tolist()}")
    return ids


# ---------------------------------------------------------------------------------------------
# Fusion: one SAM TwoWayAttentionBlock (skip_first_layer_pe), returning the image tokens

class MLPBlock(nn.Module):
    """SAM modeling/common.py MLPBlock with the ReLU TwoWayTransformer passes."""

    def __init__(self, d, hidden):
        super().__init__()
        self.lin1 = nn.Linear(d, hidden)
        self.lin2 = nn.Linear(hidden, d)
        self.act = nn.ReLU()

    def forward(self, x):
        return self.lin2(self.act(self.lin1(x)))


class TwoWayFusion(nn.Module):
    """SAM modeling/transformer.py TwoWayAttentionBlock (first-layer variant); attribute order as
    SAM's. Keys = image tokens; query PE = the prompt tokens themselves; key PE = the dense PE."""

    def __init__(self, d, heads, mlp, downsample):
        super().__init__()
        self.self_attn = A.SamAttention(d, heads)
        self.norm1 = nn.LayerNorm(d)
        self.cross_attn_token_to_image = A.SamAttention(d, heads, downsample)
        self.norm2 = nn.LayerNorm(d)
        self.mlp = MLPBlock(d, mlp)
        self.norm3 = nn.LayerNorm(d)
        self.norm4 = nn.LayerNorm(d)
        self.cross_attn_image_to_token = A.SamAttention(d, heads, downsample)

    def forward(self, image, image_pe, tokens, token_mask=None):
        """image [B, d, h, w], image_pe [1|B, d, h, w], tokens [B, T, d], token_mask [B, T] bool
        (True = padded slot: masked as a key in self-attention and image->token attention) ->
        fused image [B, d, h, w]."""
        b, c, h, w = image.shape
        if token_mask is not None and bool(token_mask.all(1).any()):
            raise ValueError("TwoWayFusion: a batch element has no unpadded prompt token")
        keys = image.flatten(2).permute(0, 2, 1)
        key_pe = image_pe.flatten(2).permute(0, 2, 1)
        q = self.norm1(self.self_attn(tokens, tokens, tokens, key_padding_mask=token_mask))
        q = self.norm2(q + self.cross_attn_token_to_image(q + tokens, keys + key_pe, keys))
        q = self.norm3(q + self.mlp(q))
        attn = self.cross_attn_image_to_token(keys + key_pe, q + tokens, q, key_padding_mask=token_mask)
        keys = self.norm4(keys + attn)
        return keys.permute(0, 2, 1).reshape(b, c, h, w)

    def fuse(self, image, image_pe, tokens, mode):
        """One frame: image [1, d, h, w], tokens [3K, d]. joint: all 3K tokens in one sequence ->
        [1, d, h, w]; per_prompt: each prompt's 3 tokens alone -> [K, d, h, w] (row k = prompt k)."""
        if mode == "joint":
            return self(image, image_pe, tokens[None])
        return torch.cat([self(image, image_pe, tokens[None, 3 * k:3 * k + 3]) for k in range(tokens.shape[0] // 3)])


# ---------------------------------------------------------------------------------------------
# BEV side

class BevEncoderSingleConv(bm.ConvModule):
    """Pro3D's BEV encoder: Conv3x3(context_channels -> bev_conv_out, no bias) + BN + ReLU at BEV
    resolution (names conv, bn)."""


class Pro3DHead(nn.Module):
    """bev_encoder (single conv) -> BEVHeight's shared_conv + one SeparateHead per task."""

    def __init__(self, cfg):
        super().__init__()
        self.bev_encoder = BevEncoderSingleConv(cfg["context_channels"], cfg["bev_conv_out"])
        self.shared_conv = bm.ConvModule(cfg["bev_conv_out"], cfg["share_conv"])
        self.task_heads = nn.ModuleList([bm.SeparateHead(cfg["share_conv"], cfg["head_conv"], len(t))
                                         for t in cfg["tasks"]])

    def forward(self, bev, taps=None):
        enc = self.bev_encoder(bev)
        shared = self.shared_conv(enc)
        if taps is not None:
            taps.update(bev_enc=enc, shared=shared)
        return [t(shared) for t in self.task_heads]


class Pro3D(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        check_config(cfg)
        self.cfg = cfg
        d = embed_dim(cfg)
        self.backbone = bm.LSSFPN(cfg, in_channels=6 if cfg["use_prior"] else 3)
        self.prompt_encoder = PromptEncoder(d, len(cfg["prompt_classes"]), (cfg["final_h"], cfg["final_w"]),
                                            cfg["prompt_pe"], cfg["prompt_half_pixel"], cfg["class_token"])
        self.fusion = TwoWayFusion(d, cfg["fusion_heads"], cfg["fusion_mlp"], cfg["fusion_downsample"])
        self.head = Pro3DHead(cfg) if cfg["bev_encoder"] == "single_conv" else bm.BEVHeightHead(cfg)
        self.group_label = group_labels(cfg)

    def image_input(self, img, prior):
        return bm.image_input(self.cfg, img, prior, "Pro3D")

    def detect(self, fused, mats, geom=None, taps=None):
        """Fused map [1, d, fH, fW] -> HeightNet, lift + voxel pooling, BEV head, decode.
        Returns (task preds, (boxes [M, 9] z bottom, scores [M], labels [M]))."""
        bb = self.backbone
        out = bb.height_net(fused, bm.camera_vector(mats))
        logits, context = out[:, :bb.D], out[:, bb.D:bb.D + bb.C]
        prob, bev = bb.lift_pool(logits, context, mats, geom)
        if taps is not None:
            taps.update(height_logits=logits, context=context, height_prob=prob, bev=bev)
        preds = self.head(bev, taps)
        return preds, bev_geom.get_bboxes(preds, bm.decode_cfg(self.cfg))[0]

    def forward(self, img, prior, mats, boxes, classes, taps=None, geom=None):
        """One frame. img, prior [1, 3, H, W] network input (prior None without use_prior); mats
        BEVHeight's dict (B = 1); boxes [K, 4] network-input pixels; classes [K]; geom: ego xyz
        [1, 1, D, fH, fW, 3] (default: from mats). Returns dict boxes [M, 9] (z bottom), scores,
        labels, prompt [M] (per_prompt: the prompt of each kept box, ascending; joint: -1, see
        link_boxes) and preds (joint: the task outputs; per_prompt: a list of them per prompt).
        taps gets every stage (per_prompt: the per-pass stages as "p{k}.<name>")."""
        x = self.image_input(img, prior)
        feats = self.backbone.img_backbone(x)
        neck = self.backbone.img_neck(feats)
        tokens = self.prompt_encoder(boxes, classes)
        pe = self.prompt_encoder.dense_pe(neck.shape[2], neck.shape[3])
        if taps is not None:
            taps.update({f"c{i + 2}": f for i, f in enumerate(feats)})
            taps.update(img_neck=neck, tokens=tokens, image_pe=pe)
        empty = dict(boxes=torch.zeros(0, 9), scores=torch.zeros(0), labels=torch.zeros(0, dtype=torch.int32),
                     prompt=torch.zeros(0, dtype=torch.long), preds=[])
        k = boxes.shape[0]
        if k == 0:
            return empty  # a prompted detector has nothing to lift
        if self.cfg["fusion_mode"] == "joint":
            fused = self.fusion.fuse(neck, pe, tokens, "joint")
            if taps is not None:
                taps["fused"] = fused
            preds, (b3, s3, l3) = self.detect(fused, mats, geom, taps)
            return dict(boxes=b3, scores=s3, labels=l3, prompt=torch.full((b3.shape[0],), -1, dtype=torch.long),
                        preds=preds)
        ids = class_ids(classes, len(self.cfg["prompt_classes"]))
        rows, all_preds = [], []
        for p in range(k):
            pt = {} if taps is not None else None
            fused = self.fusion.fuse(neck, pe, tokens[3 * p:3 * p + 3], "per_prompt")
            preds, (b3, s3, l3) = self.detect(fused, mats, geom, pt)
            all_preds.append(preds)
            if taps is not None:
                pt["fused"] = fused
                taps.update({f"p{p}.{n}": v for n, v in pt.items()})
                for t, pr in enumerate(preds):
                    taps.update({f"p{p}.task{t}.{n}": v for n, v in pr.items()})
                taps[f"p{p}.boxes"] = (b3, s3, l3)
            i = top1_of_label(s3, l3, self.group_label[int(ids[p])])
            if i is not None:
                rows.append((p, b3[i], s3[i], l3[i]))
        if not rows:
            return dict(empty, preds=all_preds)
        return dict(boxes=torch.stack([r[1] for r in rows]), scores=torch.stack([r[2] for r in rows]),
                    labels=torch.stack([r[3] for r in rows]), prompt=torch.tensor([r[0] for r in rows]),
                    preds=all_preds)


def top1_of_label(scores, labels, label):
    """Index of the highest-scoring box with this label (the first on equal scores), or None."""
    best = None
    for i in range(scores.shape[0]):
        if int(labels[i]) == label and (best is None or float(scores[i]) > float(scores[best])):
            best = i
    return best


# ---------------------------------------------------------------------------------------------
# Prompts and the 2D <-> 3D link

def prompts_to_network(boxes, ida):
    """2D detector boxes [K, 4] xyxy in original-image pixels -> network-input pixels through the
    image's ida (4x4; test-time ida is scale + crop, so corners stay corners)."""
    ida = torch.as_tensor(ida, dtype=torch.float32)
    c = boxes.reshape(-1, 2, 2)
    x = ida[0, 0] * c[..., 0] + ida[0, 1] * c[..., 1] + ida[0, 3]
    y = ida[1, 0] * c[..., 0] + ida[1, 1] * c[..., 1] + ida[1, 3]
    return torch.stack([x, y], -1).reshape(-1, 4)


def iou_2d(a, b):
    """IoU of two xyxy boxes (continuous coordinates); 0 when the union is empty."""
    iw = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    ih = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = iw * ih
    union = max(0.0, a[2] - a[0]) * max(0.0, a[3] - a[1]) + max(0.0, b[2] - b[0]) * max(0.0, b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def link_boxes(boxes, scores, labels, prompt_boxes, prompt_classes, K, lidar2cam, img_wh, cfg, box_prompt=None):
    """docs/pro3d.md "2D <-> 3D link". boxes [M, >=7] decoded (x y z_bottom dx dy dz yaw ...),
    scores / labels [M] (global head labels); prompt_boxes [K, 4] xyxy original-image pixels;
    prompt_classes [K]; K (3x3) and lidar2cam (T_l2c, 4x4) of the original image, img_wh (W, H).
    box_prompt None: joint mode (greedy by descending score, ties by index; each box takes the
    unassigned prompt of its group with the highest IoU >= link_iou, ties by prompt index).
    box_prompt [M]: per_prompt mode (box i belongs to prompt box_prompt[i]).
    Returns float64 numpy: proj [M, 4] (projected, clipped 2D boxes), iou [M, K] (with every
    prompt), assign [M] (prompt index, -1 = unsupported), iou_2d [M] (with the assigned / own
    prompt; an unsupported joint box reports its best IoU over the prompts of its group, 0 if
    none), unlifted [K] (1 = no box)."""
    b = np.asarray(boxes, dtype=np.float64)
    m, kp = b.shape[0], prompt_boxes.shape[0]
    P = np.concatenate([np.asarray(K, dtype=np.float64), np.zeros((3, 1))], 1)
    T = np.asarray(lidar2cam, dtype=np.float64)
    proj = np.array([bev_geom.box_image_rect(b[i], P, T, img_wh) for i in range(m)]).reshape(m, 4)
    pb = np.asarray(prompt_boxes, dtype=np.float64)
    iou = np.array([[iou_2d(proj[i], pb[k]) for k in range(kp)] for i in range(m)]).reshape(m, kp)
    grp = [group_labels(cfg)[int(c)] for c in class_ids(torch.as_tensor(prompt_classes), len(cfg["prompt_classes"]))]
    lab = [int(v) for v in np.asarray(labels)]
    thr = float(cfg["link_iou"])
    assign, best = np.full(m, -1.0), np.zeros(m)
    if box_prompt is None:
        taken = set()
        order = sorted(range(m), key=lambda i: (-float(scores[i]), i))
        for i in order:
            same = [k for k in range(kp) if grp[k] == lab[i]]
            best[i] = max([iou[i, k] for k in same], default=0.0)
            cands = [k for k in same if k not in taken and iou[i, k] >= thr]
            if cands:
                k = max(cands, key=lambda c: (iou[i, c], -c))
                taken.add(k)
                assign[i], best[i] = k, iou[i, k]
        unlifted = np.array([0.0 if k in taken else 1.0 for k in range(kp)])
    else:
        own = [int(v) for v in np.asarray(box_prompt)]
        for i, k in enumerate(own):
            best[i] = iou[i, k]
            assign[i] = k if iou[i, k] >= thr else -1
        unlifted = np.array([0.0 if k in own else 1.0 for k in range(kp)])
    return dict(proj=proj, iou=iou, assign=assign, iou_2d=best, unlifted=unlifted)


# ---------------------------------------------------------------------------------------------

def randomize_(model, seed):
    """bev_model.randomize_ (convs, linears, BN, DCN) plus LayerNorm affine, the corner / class
    embeddings and the Gaussian matrix, all from generators seeded by seed."""
    bm.randomize_(model, seed)
    g = torch.Generator().manual_seed(seed + 2)
    for _, m in model.named_modules():
        if isinstance(m, nn.LayerNorm):
            m.weight.data.copy_(1.0 + 0.2 * torch.randn(m.weight.shape, generator=g))
            m.bias.data.copy_(0.1 * torch.randn(m.bias.shape, generator=g))
    pe = model.prompt_encoder
    pe.pe_gaussian.copy_(torch.randn(pe.pe_gaussian.shape, generator=g))
    pe.corner_embed.weight.data.copy_(torch.randn(pe.corner_embed.weight.shape, generator=g))
    if hasattr(pe, "class_embed"):
        pe.class_embed.weight.data.copy_(torch.randn(pe.class_embed.weight.shape, generator=g))
    return model

