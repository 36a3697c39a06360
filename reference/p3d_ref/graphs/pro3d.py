"""Golden graphs of the Pro3D 3D branch (contract: docs/pro3d.md; reference: p3d_ref/pro3d_model.py).

  pro3d_prompt_encoder  K boxes + classes -> 3K prompt tokens (input shape "K")
  pro3d_fusion          one TwoWayAttentionBlock on an image map (input shape 1,d,h,w): image PE
                        and the fused map; joint (K prompts in one sequence) or per_prompt
  pro3d_bev_encoder     the single Conv3x3 + BN + ReLU BEV encoder (input shape N,C,Y,X)
  pro3d                 the whole 3D branch at a tiny config (input shape 1,3,H,W): every stage,
                        the decoded boxes, per_prompt's per-pass stages and kept boxes
  pro3d_link            the 2D <-> 3D link of decoded boxes and prompts (input shape "M")

Weights use the model's state-dict names (prompt_encoder.*, fusion.*, head.bev_encoder.*, the whole
Pro3D state dict for pro3d), so the engine loads goldens and exported checkpoints alike.

Conditioning: inputs are random, and a draw is rejected (the next sub-seed is tried, up to 200)
when a discrete decision sits near its threshold, so the tolerance cannot flip it: decoding must
give the same boxes with the score threshold moved by 1e-3, the centre range by 0.05 m and the
circle-NMS radii by 1 % + 0.02; the top-k cut (max_num) must not split scores closer than 1e-4;
NMS neighbours (within 1.05 radius) and the boxes either side of the post_max_size cut differ in
score by >= 1e-4; per_prompt's top-1 box of the
prompt's group leads the second by >= 1e-3 and every pass has one; the link's IoUs lie >= 0.03
from link_iou and a box's two best candidate prompts differ by >= 0.02."""
import math

import numpy as np
import torch

from p3d_ref import bev_geom
from p3d_ref import bev_model as bm
from p3d_ref import nn_basic
from p3d_ref import pro3d_model as pm
from p3d_ref.graphs import Graph
from p3d_ref.graphs import bev as gb

ATTEMPTS = 200
MAX_PER_PROMPT = 16  # per_prompt goldens: p{k}.boxes tolerances exist for k < 16


def _gen(seed, k):
    return torch.Generator().manual_seed(seed * 1000 + 29 + k)


def _config_error(e):
    raise SystemExit(f"make_golden: {e}")


def _draw_prompts(g, k, hw, num_classes):
    """k boxes xyxy in network pixels (some reaching past the border) and float class ids."""
    h, w = hw
    x0 = torch.rand(k, generator=g) * 0.8 * w - 0.05 * w
    y0 = torch.rand(k, generator=g) * 0.8 * h - 0.05 * h
    bw = 4 + torch.rand(k, generator=g) * 0.35 * w
    bh = 4 + torch.rand(k, generator=g) * 0.35 * h
    classes = torch.randint(0, num_classes, (k,), generator=g).float()
    return torch.stack([x0, y0, x0 + bw, y0 + bh], 1), classes


# ---------------------------------------------------------------- prompt encoder

def run_prompt_encoder(cfg, shape, seed):
    if len(shape) != 1:
        raise SystemExit(f"make_golden: pro3d_prompt_encoder needs an input shape 'K', got {shape}")
    d = cfg["d"]
    if cfg["prompt_pe"] not in ("fourier", "linear") or cfg["class_token"] not in ("embed", "id"):
        raise SystemExit("make_golden: config key 'prompt_pe' / 'class_token': fourier|linear / embed|id")
    if cfg["prompt_pe"] == "fourier" and d % 2:
        raise SystemExit("make_golden: config key 'd': must be even for Fourier features")
    hw = (cfg["final_h"], cfg["final_w"])
    pe = pm.PromptEncoder(d, cfg["num_classes"], hw, cfg["prompt_pe"], cfg["prompt_half_pixel"], cfg["class_token"])
    g = _gen(seed, 1)
    for name, t in sorted(pe.state_dict().items()):
        t.copy_(torch.randn(t.shape, generator=g))
    boxes, classes = _draw_prompts(g, shape[0], hw, cfg["num_classes"])
    weights = {"prompt_encoder." + k: v for k, v in pe.state_dict().items()}
    return weights, {"boxes": boxes, "classes": classes}, {"tokens": pe(boxes, classes)}


# ---------------------------------------------------------------- fusion

def init_fusion_(fusion, g):
    """Linear weights N(0, 1/fan_in), biases N(0, 0.1^2), LayerNorm gamma 1 + N(0, 0.2^2), beta N(0, 0.1^2)."""
    for name, p in sorted(fusion.named_parameters()):
        if name.startswith("norm"):
            p.data.copy_((1.0 if name.endswith("weight") else 0.0) + (0.2 if name.endswith("weight") else 0.1)
                         * torch.randn(p.shape, generator=g))
        elif name.endswith("weight"):
            p.data.copy_(torch.randn(p.shape, generator=g) / math.sqrt(p.shape[1]))
        else:
            p.data.copy_(0.1 * torch.randn(p.shape, generator=g))


def padded_joint(fusion, image, pe, token_sets):
    """Joint fusion of several frames as one padded batch: token_sets list of [T_i, d] ->
    fused [B, d, h, w] (frame i = image[0] for every i), padded slots masked."""
    t = max(s.shape[0] for s in token_sets)
    d = image.shape[1]
    tok = torch.zeros(len(token_sets), t, d)
    mask = torch.ones(len(token_sets), t, dtype=torch.bool)
    for i, s in enumerate(token_sets):
        tok[i, :s.shape[0]] = s
        mask[i, :s.shape[0]] = False
    return fusion(image.expand(len(token_sets), -1, -1, -1), pe, tok, mask)


def run_fusion(cfg, shape, seed):
    if len(shape) != 4 or shape[0] != 1:
        raise SystemExit(f"make_golden: pro3d_fusion needs an input shape 1,d,h,w, got {shape}")
    _, d, h, w = shape
    heads, r = cfg["heads"], cfg["downsample"]
    if d % r or d % heads or (d // r) % heads:
        raise SystemExit(f"make_golden: config key 'heads': d = {d} and d / downsample must be multiples of it")
    if cfg["fusion_mode"] not in ("joint", "per_prompt"):
        raise SystemExit("make_golden: config key 'fusion_mode': joint | per_prompt")
    pe = pm.PromptEncoder(d, 1, (h * 16, w * 16), cfg["prompt_pe"], True, "id")
    fusion = pm.TwoWayFusion(d, heads, cfg["mlp"], r)
    g = _gen(seed, 2)
    pe.pe_gaussian.copy_(torch.randn(pe.pe_gaussian.shape, generator=g))
    init_fusion_(fusion, g)
    k = cfg["num_prompts"]
    if not isinstance(k, int) or isinstance(k, bool) or k < 1:
        raise SystemExit(f"make_golden: config key 'num_prompts': {k!r} is not a positive integer")
    image = torch.randn(1, d, h, w, generator=g)
    tokens = torch.randn(3 * k, d, generator=g)
    image_pe = pe.dense_pe(h, w)
    fused = fusion.fuse(image, image_pe, tokens, cfg["fusion_mode"])
    if cfg["fusion_mode"] == "joint":
        # the masked batch (this frame + one with fewer prompts) reproduces the unpadded result
        other = tokens[:3 * max(1, k - 2)] * 0.5
        both = padded_joint(fusion, image, image_pe, [tokens, other])
        for i, ref in enumerate([fused[0], fusion.fuse(image, image_pe, other, "joint")[0]]):
            err = float((both[i] - ref).abs().max())
            if err > 1e-5:
                raise AssertionError(f"pro3d_fusion: padded joint batch element {i} differs by {err}")
    weights = {"prompt_encoder.pe_gaussian": pe.pe_gaussian.clone()}
    weights.update({"fusion." + k_: v for k_, v in fusion.state_dict().items()})
    return weights, {"image": image, "tokens": tokens}, {"image_pe": image_pe, "fused": fused}


# ---------------------------------------------------------------- BEV encoder

def run_bev_encoder(cfg, shape, seed):
    if len(shape) != 4:
        raise SystemExit(f"make_golden: pro3d_bev_encoder needs an input shape N,C,Y,X, got {shape}")
    enc = pm.BevEncoderSingleConv(shape[1], cfg["bev_conv_out"]).eval()  # running stats, as the engine folds them
    g = _gen(seed, 3)
    w = enc.conv.weight
    w.data.copy_(torch.randn(w.shape, generator=g) * math.sqrt(2.0 / w[0].numel()))
    nn_basic.randomize_bn(enc, g)
    x = torch.randn(*shape, generator=g).abs()  # pooled BEV features are sums of non-negative-ish terms
    weights = {"head.bev_encoder." + k: v for k, v in enc.state_dict().items()}
    return weights, {"bev": x}, {"bev_enc": enc(x)}


# ---------------------------------------------------------------- the whole 3D branch

GRAPH_KEYS = ("num_prompts",)
PRO3D_GRAPH = dict({k: v for k, v in pm.PRO3D_TINY.items() if k not in ("final_h", "final_w")},
                   **{k: gb.SMALL[k] for k in gb.CAMERA_KEYS}, num_prompts=5)


def model_config(cfg, shape):
    if len(shape) != 4 or shape[0] != 1 or shape[1] != 3:
        raise SystemExit(f"make_golden: pro3d needs an input shape 1,3,H,W (one frame), got {shape}")
    mc = {k: v for k, v in cfg.items() if k not in gb.CAMERA_KEYS + GRAPH_KEYS}
    mc.update(preset="pro3d_tiny", final_h=int(shape[2]), final_w=int(shape[3]))
    try:
        return pm.make_config(mc)
    except ValueError as e:
        _config_error(e)


def _decode_count(preds, dc):
    return int(bev_geom.get_bboxes(preds, dc)[0][1].numel())


def decode_well_conditioned(preds, mc):
    """True if no discrete decoding decision of preds sits near its threshold (module docstring)."""
    dc = bm.decode_cfg(mc)
    n = _decode_count(preds, dc)
    thr, pcr, rad = dc["score_threshold"], dc["post_center_range"], dc["min_radius"]
    grow = [-0.05, -0.05, -0.05, 0.05, 0.05, 0.05]
    for change in (dict(score_threshold=thr + 1e-3), dict(score_threshold=thr - 1e-3),
                   dict(post_center_range=[v + s for v, s in zip(pcr, grow)]),
                   dict(post_center_range=[v - s for v, s in zip(pcr, grow)]),
                   dict(min_radius=[r * 1.01 + 0.02 for r in rad]), dict(min_radius=[r * 0.99 - 0.02 for r in rad])):
        if _decode_count(preds, dict(dc, **change)) != n:
            return False
    for t, p in enumerate(preds):
        s = p["heatmap"].sigmoid().flatten().sort(descending=True).values
        k = min(dc["max_num"], s.numel())
        if k < s.numel() and float(s[k - 1] - s[k]) < 1e-4:
            return False
        r = bev_geom.decode_task(p, dc)[0]
        xy, sc = r["bboxes"][:, :2].double(), r["scores"].double()
        dets = torch.cat([r["bboxes"][:, :2], r["scores"].view(-1, 1)], 1).numpy()
        kept = bev_geom.circle_nms(dets, rad[t], dets.shape[0] + 1)
        cut = dc["post_max_size"]
        if len(kept) > cut and float(sc[kept[cut - 1]] - sc[kept[cut]]) < 1e-4:
            return False
        near = torch.cdist(xy, xy) ** 2 <= 1.05 * rad[t] + 0.02
        gap = (sc[:, None] - sc[None, :]).abs()
        near.fill_diagonal_(False)
        if bool((near & (gap < 1e-4)).any()):
            return False
    return True


def per_prompt_well_conditioned(taps, classes, mc):
    glab = pm.group_labels(mc)
    for p, c in enumerate(classes.long().tolist()):
        _, s3, l3 = taps[f"p{p}.boxes"]
        s = sorted((float(v) for v, lab in zip(s3, l3) if int(lab) == glab[c]), reverse=True)
        if not s or (len(s) > 1 and s[0] - s[1] < 1e-3):
            return False
    return True


def run_pro3d(cfg, shape, seed):
    mc = model_config(cfg, shape)
    hw = (mc["final_h"], mc["final_w"])
    model = pm.randomize_(pm.Pro3D(mc), seed).eval()
    mats = gb.synthetic_camera(cfg, hw, 1)
    cam = bm.camera_vector(mats)
    geom = bm.geometry(model.backbone.frustum, mats)
    g = _gen(seed, 4)
    gb.calibrate_camera_bn_(model.backbone.height_net.bn, cam, g)
    k = cfg["num_prompts"]
    if not isinstance(k, int) or isinstance(k, bool) or not 1 <= k <= (MAX_PER_PROMPT if mc["fusion_mode"] == "per_prompt" else 64):
        raise SystemExit(f"make_golden: config key 'num_prompts': {k!r} outside [1, {MAX_PER_PROMPT}] (per_prompt) "
                         "or [1, 64] (joint)")
    ncls = len(mc["prompt_classes"])

    def draw(gen):
        img = torch.randn(1, 3, *hw, generator=gen)
        prior = torch.randn(1, 3, *hw, generator=gen) if mc["use_prior"] else None
        return (img, prior) + _draw_prompts(gen, k, hw, ncls)

    img, prior, boxes, classes = draw(g)
    res = model(img, prior, mats, boxes, classes, None, geom)
    gb.rescale_heads_(model.head.task_heads, res["preds"] if mc["fusion_mode"] == "joint" else res["preds"][0])
    for attempt in range(ATTEMPTS):
        img, prior, boxes, classes = draw(_gen(seed, 100 + attempt))
        taps = {}
        res = model(img, prior, mats, boxes, classes, taps, geom)
        preds = [res["preds"]] if mc["fusion_mode"] == "joint" else res["preds"]
        if all(decode_well_conditioned(p, mc) for p in preds) and (
                mc["fusion_mode"] == "joint" or per_prompt_well_conditioned(taps, classes, mc)):
            break
    else:
        raise SystemExit(f"make_golden: pro3d: no well-conditioned input in {ATTEMPTS} draws (seed {seed})")
    outs = {}
    for name, v in taps.items():
        outs[name] = gb.box_rows(*v) if name.endswith(".boxes") else v
    if mc["fusion_mode"] == "joint":
        for t, p in enumerate(res["preds"]):
            outs.update({f"task{t}.{n}": v for n, v in p.items()})
    else:
        outs["box_prompt"] = res["prompt"].float()
    outs["boxes"] = gb.box_rows(res["boxes"], res["scores"], res["labels"])
    inputs = {"img": img, "cam_vec": cam, "geom_xyz": geom[0, 0].contiguous(), "prompt_boxes": boxes,
              "prompt_classes": classes}
    if prior is not None:
        inputs["prior"] = prior
    return dict(model.state_dict()), inputs, outs


# ---------------------------------------------------------------- 2D <-> 3D link

LINK_DEFAULTS = dict({k: pm.PRO3D_KEYS[k] for k in ("prompt_classes", "class_groups", "link_iou", "fusion_mode")},
                     tasks=pm.FUNCTION_TASKS, img_w=400, img_h=240, focal=300.0, cam_height=6.0, cam_pitch_deg=15.0,
                     cam_yaw_deg=5.0)
SIZES = [(1.8, 4.5, 1.6), (0.7, 1.8, 1.6), (0.6, 0.6, 1.7)]  # dx (width), dy (length along yaw), dz per task


def _jitter(box, g, scale):
    w, h = box[2] - box[0], box[3] - box[1]
    return box + torch.randn(4, generator=g).double() * scale * torch.tensor([w, h, w, h], dtype=torch.float64)


def _draw_link(g, m, cfg, P, T):
    """m decoded rows in front of the camera (box 1 partly behind box 0), prompts made from their
    projections, and for joint: one decoy of another group, one prompt without a box."""
    nt = len(cfg["tasks"])
    lab = torch.randint(0, nt, (m,), generator=g)
    x = 10 + torch.rand(m, generator=g) * 25
    y = -8 + torch.rand(m, generator=g) * 16
    x[1], y[1], lab[1] = x[0] + 1.5, y[0] + 0.4, lab[0]
    size = torch.tensor([SIZES[min(int(v), len(SIZES) - 1)] for v in lab]) * (0.8 + 0.4 * torch.rand(m, 3, generator=g))
    yaw = (torch.rand(m, generator=g) * 2 - 1) * math.pi
    score = torch.sort(0.2 + 0.7 * torch.rand(m, generator=g), descending=True).values[torch.randperm(m, generator=g)]
    rows = torch.cat([torch.stack([x, y, torch.zeros(m)], 1), size, yaw[:, None], torch.zeros(m, 2), score[:, None],
                      lab.float()[:, None]], 1).float()
    proj = torch.tensor([bev_geom.box_image_rect(r.double().numpy(), P, T, (cfg["img_w"], cfg["img_h"])) for r in rows])
    members = {pm.head_classes(cfg).index(name): [cfg["prompt_classes"].index(c) for c in ms]
               for name, ms in cfg["class_groups"].items()}

    def cls_of(label):
        ms = members[label]
        return ms[int(torch.randint(0, len(ms), (1,), generator=g))]

    prompts, classes, box_prompt = [], [], []
    per_prompt = cfg["fusion_mode"] == "per_prompt"
    for i in range(m):
        if per_prompt or torch.rand(1, generator=g) < 0.75:
            far = per_prompt and i == m - 1  # its prompt sits elsewhere: an unsupported box
            b = proj[i] + (torch.tensor([0.8, 0.0, 0.8, 0.0], dtype=torch.float64) * (proj[i, 2] - proj[i, 0]) if far else 0)
            box_prompt.append(len(prompts))
            prompts.append(_jitter(b, g, 0.06))
            classes.append(cls_of(int(lab[i])))
    if not per_prompt:
        other = (int(lab[0]) + 1) % nt
        prompts.append(_jitter(proj[0], g, 0.03))
        classes.append(cls_of(other))
    prompts.append(torch.tensor([5.0, 5.0, 25.0, 45.0], dtype=torch.float64))
    classes.append(cls_of(int(lab[0])))
    order = torch.randperm(len(prompts), generator=g)
    inv = torch.argsort(order)
    pb = torch.stack(prompts)[order].float()
    pc = torch.tensor(classes)[order].float()
    return rows, pb, pc, (inv[torch.tensor(box_prompt)].float() if per_prompt else None)


def link_well_conditioned(out, rows, pc, cfg, box_prompt):
    thr = float(cfg["link_iou"])
    glab = pm.group_labels(cfg)
    if box_prompt is None and not (out["assign"] >= 0).any():
        return False
    for i in range(rows.shape[0]):
        same = sorted((out["iou"][i, k] for k in range(pc.shape[0]) if glab[int(pc[k])] == int(rows[i, 10])),
                      reverse=True)
        if any(abs(v - thr) < 0.03 for v in same) or (len(same) > 1 and same[0] >= thr and same[0] - same[1] < 0.02):
            return False
    return True


def run_link(cfg, shape, seed):
    if len(shape) != 1 or shape[0] < 2:
        raise SystemExit(f"make_golden: pro3d_link needs an input shape 'M' (>= 2 boxes), got {shape}")
    lc = {k: cfg[k] for k in ("prompt_classes", "class_groups", "link_iou", "fusion_mode", "tasks")}
    try:
        pm.check_config(dict(pm.PRO3D_TINY, **lc, min_radius=[1.0] * len(cfg["tasks"])))
    except ValueError as e:
        _config_error(e)
    K = torch.from_numpy(gb.synthetic_intrinsics(dict(cfg, orig_scale=1.0), (cfg["img_h"], cfg["img_w"]))).float()
    T = torch.from_numpy(gb.synthetic_lidar2cam(cfg)).float()
    P = np.concatenate([K.double().numpy(), np.zeros((3, 1))], 1)
    for attempt in range(ATTEMPTS):
        rows, pb, pc, box_prompt = _draw_link(_gen(seed, 300 + attempt), shape[0], cfg, P, T.double().numpy())
        out = pm.link_boxes(rows[:, :9], rows[:, 9], rows[:, 10].long(), pb, pc, K, T, (cfg["img_w"], cfg["img_h"]),
                            lc, box_prompt)
        if link_well_conditioned(out, rows, pc, lc, box_prompt):
            break
    else:
        raise SystemExit(f"make_golden: pro3d_link: no well-conditioned draw in {ATTEMPTS} (seed {seed})")
    inputs = {"boxes": rows, "prompt_boxes": pb, "prompt_classes": pc, "intrin": K, "lidar2cam": T}
    if box_prompt is not None:
        inputs["box_prompt"] = box_prompt
    return {}, inputs, {k: torch.from_numpy(v).float() for k, v in out.items()}


# ---------------------------------------------------------------- registry

_EXACT = {"atol": 0.0, "rtol": 0.0, "nmse": 0.0}
_ROWS = dict(gb.NET_TOL["outputs"]["boxes0"])
PRO3D_TOL = {"atol": 2e-4, "rtol": 2e-3, "nmse": 1e-6,
             "outputs": dict({"boxes": _ROWS, "box_prompt": _EXACT}, **{f"p{k}.boxes": _ROWS for k in range(MAX_PER_PROMPT)})}
LINK_TOL = {"atol": 1e-4, "rtol": 1e-4, "nmse": 1e-9,
            "outputs": {"proj": {"atol": 2e-3, "rtol": 1e-5, "nmse": 1e-9}, "assign": _EXACT, "unlifted": _EXACT}}

GRAPHS = {
    "pro3d_prompt_encoder": Graph(
        defaults={"d": 64, "final_h": 64, "final_w": 128, "num_classes": 9, "prompt_pe": "fourier",
                  "prompt_half_pixel": True, "class_token": "embed"},
        run=run_prompt_encoder, input_shape="7", tolerance={"atol": 1e-4, "rtol": 1e-4, "nmse": 1e-9},
        doc="box + class prompts -> 3K tokens (in/boxes [K,4] network px, in/classes [K] float; out/tokens [3K,d])"),
    "pro3d_fusion": Graph(
        defaults={"heads": 2, "downsample": 2, "mlp": 32, "prompt_pe": "fourier", "num_prompts": 5,
                  "fusion_mode": "joint"},
        run=run_fusion, input_shape="1,64,7,9", tolerance={"atol": 1e-4, "rtol": 1e-3, "nmse": 1e-8},
        doc="SAM TwoWayAttentionBlock (skip_first_layer_pe) -> out/image_pe, out/fused ([K,d,h,w] per_prompt)"),
    "pro3d_bev_encoder": Graph(defaults={"bev_conv_out": 8}, run=run_bev_encoder, input_shape="1,8,16,16",
                               tolerance={"atol": 1e-4, "rtol": 1e-4, "nmse": 1e-9},
                               doc="Conv3x3 (no bias) + BN + ReLU: in/bev -> out/bev_enc"),
    "pro3d": Graph(defaults=PRO3D_GRAPH, run=run_pro3d, input_shape="1,3,64,128", tolerance=PRO3D_TOL,
                   doc="whole Pro3D 3D branch: every stage, decoded boxes; per_prompt: p{k}.* per pass + kept boxes"),
    "pro3d_link": Graph(defaults=LINK_DEFAULTS, run=run_link, input_shape="8", tolerance=LINK_TOL,
                        doc="2D <-> 3D link: projected boxes, IoU with every prompt, assignment, unlifted prompts"),
}
