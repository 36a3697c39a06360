#!/bin/bash
# The Pro3D PyTorch reference (reference/p3d_ref/pro3d_model.py) against properties docs/pro3d.md
# fixes: joint fusion of a padded, masked batch equals each frame alone; per_prompt with one prompt
# equals joint with that prompt; the Fourier PE is [all sines | all cosines] of (x, y) @ G, checked
# against a hand computation; the "id" class token is (index + 1) * ones; K = 0 runs no 3D side;
# a use_prior model refuses a frame without a prior; the link's greedy assignment on a hand-made
# case. Each check also runs a variant that must FAIL (no mask, swapped order, ...), so none of
# them passes vacuously. Needs /usr/bin/python3 with torch; run from the repo root.
set -u
SRC=${P3D_SOURCE_DIR:-$(pwd)}
PYTHONPATH="$SRC/reference" /usr/bin/python3 - <<'PYEOF'
import math
import sys

import torch

from p3d_ref import bev_model as bm
from p3d_ref import pro3d_model as pm
from p3d_ref.graphs import bev as gb
from p3d_ref.graphs import pro3d as gp

torch.set_num_threads(1)
fails = []


def check(name, ok, detail=""):
    print(("ok   " if ok else "FAIL ") + name + (f" ({detail})" if detail else ""))
    if not ok:
        fails.append(name)


def maxdiff(a, b):
    return float((a - b).abs().max())


g = torch.Generator().manual_seed(5)
with torch.no_grad():
    # 1. padded joint == unpadded joint (garbage, not zeros, in the padded slots)
    d, h, w = 32, 5, 7
    fusion = pm.TwoWayFusion(d, 4, 24, 2).eval()
    gp.init_fusion_(fusion, g)
    pe = pm.PromptEncoder(d, 3, (h * 16, w * 16))
    image = torch.randn(1, d, h, w, generator=g)
    ipe = pe.dense_pe(h, w)
    sets = [torch.randn(3 * k, d, generator=g) for k in (5, 2, 1)]
    tok = torch.randn(3, 15, d, generator=g) * 3
    mask = torch.ones(3, 15, dtype=torch.bool)
    for i, s in enumerate(sets):
        tok[i, :s.shape[0]] = s
        mask[i, :s.shape[0]] = False
    batch = fusion(image.expand(3, -1, -1, -1), ipe, tok, mask)
    alone = [fusion.fuse(image, ipe, s, "joint")[0] for s in sets]
    err = max(maxdiff(batch[i], alone[i]) for i in range(3))
    check("padded joint batch == each frame alone", err < 1e-5, f"max |diff| {err:.2e}")
    unmasked = fusion(image.expand(3, -1, -1, -1), ipe, tok, None)
    err = maxdiff(unmasked[1], alone[1])
    check("without the key-padding mask the padded frame differs", err > 1e-3, f"max |diff| {err:.2e}")
    try:
        fusion(image, ipe, tok[:1], torch.ones(1, 15, dtype=torch.bool))
        check("an all-padded frame is refused", False)
    except ValueError:
        check("an all-padded frame is refused", True)

    # 2. per_prompt with K = 1 == joint with K = 1 (whole model); per_prompt pass k == joint of prompt k alone
    shape = [1, 3, 64, 128]
    res = {}
    for mode in ("joint", "per_prompt"):
        mc = gp.model_config(dict(gp.PRO3D_GRAPH, fusion_mode=mode, img_base_width=4), shape)
        model = pm.randomize_(pm.Pro3D(mc), 11).eval()
        mats = gb.synthetic_camera(gp.PRO3D_GRAPH, (64, 128), 1)
        gg = torch.Generator().manual_seed(12)
        gb.calibrate_camera_bn_(model.backbone.height_net.bn, bm.camera_vector(mats), gg)
        img, prior = torch.randn(1, 3, 64, 128, generator=gg), torch.randn(1, 3, 64, 128, generator=gg)
        boxes, classes = gp._draw_prompts(gg, 3, (64, 128), 9)
        classes[:] = torch.tensor([0.0, 4.0, 6.0])  # car -> vehicle, pedestrian, tricyclist -> cyclist
        one = {}
        out1 = model(img, prior, mats, boxes[:1], classes[:1], one)
        many = {}
        outk = model(img, prior, mats, boxes, classes, many)
        res[mode] = (model, one, out1, many, outk, mc)
    j_model, j_one, j_out, _, _, mc = res["joint"]
    p_model, p_one, p_out, p_many, p_outk, _ = res["per_prompt"]
    check("joint and per_prompt models have the same weights (same seed)",
          all(torch.equal(a, b) for a, b in zip(j_model.state_dict().values(), p_model.state_dict().values())))
    check("K=1: per_prompt fused == joint fused", maxdiff(p_one["p0.fused"], j_one["fused"]) == 0.0)
    i = pm.top1_of_label(j_out["scores"], j_out["labels"], pm.group_labels(mc)[0])
    check("K=1: joint has a box of the prompt's group", i is not None)
    if i is not None:
        same = (p_out["boxes"].shape[0] == 1 and torch.equal(p_out["boxes"][0], j_out["boxes"][i])
                and float(p_out["scores"][0]) == float(j_out["scores"][i]) and int(p_out["prompt"][0]) == 0)
        check("K=1: per_prompt box == joint's top-1 box of the group", same)
    for k in range(3):
        solo = {}
        j_model(img, prior, mats, boxes[k:k + 1], classes[k:k + 1], solo)
        check(f"per_prompt pass {k} fused == joint run of prompt {k} alone",
              maxdiff(p_many[f"p{k}.fused"], solo["fused"]) < 1e-6)
    check("per_prompt passes differ from each other", maxdiff(p_many["p0.fused"], p_many["p1.fused"]) > 1e-3)
    glab = pm.group_labels(mc)
    check("per_prompt keeps boxes of each prompt's group",
          all(int(p_outk["labels"][r]) == glab[int(classes[int(p_outk["prompt"][r])])] for r in range(len(p_outk["prompt"]))))

    # K = 0: no 3D side; use_prior without a prior is refused
    empty = j_model(img, prior, mats, torch.zeros(0, 4), torch.zeros(0), {})
    check("K=0: no boxes", empty["boxes"].shape == (0, 9) and empty["preds"] == [])
    try:
        j_model(img, None, mats, boxes, classes)
        check("use_prior model refuses a frame without a prior", False)
    except ValueError:
        check("use_prior model refuses a frame without a prior", True)

    # 3. Fourier PE layout vs a hand computation for one point
    dd, H, W = 8, 48, 80
    enc = pm.PromptEncoder(dd, 3, (H, W), "fourier", True, "id")
    enc.pe_gaussian.copy_(torch.randn(2, dd // 2, generator=g))
    enc.corner_embed.weight.data.zero_()
    box = torch.tensor([[13.0, 7.0, 61.0, 40.0]])
    t0 = enc(box, torch.tensor([1.0]))[0].double()
    G = enc.pe_gaussian.double()

    def hand(x, y):
        ux, uy = (x + 0.5) / W, (y + 0.5) / H
        v = [2 * math.pi * ((2 * ux - 1) * float(G[0, j]) + (2 * uy - 1) * float(G[1, j])) for j in range(dd // 2)]
        return torch.tensor([math.sin(a) for a in v] + [math.cos(a) for a in v], dtype=torch.float64)

    check("Fourier PE == [sin | cos] of (x, y) @ G (hand)", maxdiff(t0, hand(13.0, 7.0)) < 1e-5,
          f"max |diff| {maxdiff(t0, hand(13.0, 7.0)):.2e}")
    check("(y, x) order would differ", maxdiff(t0, hand(7.0, 13.0)) > 1e-2)
    inter = torch.stack([hand(13.0, 7.0)[:dd // 2], hand(13.0, 7.0)[dd // 2:]], 1).flatten()
    check("interleaved sin/cos would differ", maxdiff(t0, inter) > 1e-2)
    dense = enc.dense_pe(3, 5)[0, :, 1, 4].double()
    ux, uy = 4.5 / 5, 1.5 / 3
    v = [2 * math.pi * ((2 * ux - 1) * float(G[0, j]) + (2 * uy - 1) * float(G[1, j])) for j in range(dd // 2)]
    want = torch.tensor([math.sin(a) for a in v] + [math.cos(a) for a in v], dtype=torch.float64)
    check("dense PE at (i=1, j=4) uses ((j+0.5)/w, (i+0.5)/h)", maxdiff(dense, want) < 1e-5)

    # 4. class "id" token = (index + 1) * ones
    cls = torch.tensor([0.0, 2.0, 1.0])
    toks = enc(torch.tensor([[1.0, 2, 3, 4], [5, 6, 7, 8], [9, 10, 11, 12]]), cls)
    ok = all(torch.equal(toks[3 * k + 2], torch.full((dd,), float(c) + 1)) for k, c in enumerate(cls.tolist()))
    check("class 'id' token == (index + 1) * ones, rows 3k+2", ok)
    check("class 0's id token is not the zero vector", bool(toks[2].abs().sum() > 0))
    try:
        enc(box, torch.tensor([2.5]))
        check("a non-integer class is refused", False)
    except ValueError:
        check("a non-integer class is refused", True)

    # 5. link: hand-made joint case (two vehicle boxes, one prompt between them, one decoy)
    cfg = dict(pm.PRO3D_KEYS, tasks=pm.FUNCTION_TASKS)
    K = torch.tensor([[300.0, 0, 200], [0, 300, 120], [0, 0, 1]])
    T = torch.from_numpy(gb.synthetic_lidar2cam(dict(cam_pitch_deg=15.0, cam_yaw_deg=0.0, cam_height=6.0))).float()
    rows = torch.tensor([[20.0, 0.0, 0.0, 1.8, 4.5, 1.6, 0.3], [21.0, 0.3, 0.0, 1.8, 4.5, 1.6, 0.3]])
    lab = torch.tensor([0, 0])
    p = pm.link_boxes(rows, torch.tensor([0.5, 0.9]), lab, torch.zeros(0, 4), torch.zeros(0), K, T, (400, 240), cfg)
    prompt = torch.from_numpy(p["proj"][0]).float().reshape(1, 4)
    pb = torch.cat([prompt, prompt])
    pc = torch.tensor([0.0, 4.0])  # car (vehicle group) and pedestrian (decoy, other group)
    out = pm.link_boxes(rows, torch.tensor([0.5, 0.9]), lab, pb, pc, K, T, (400, 240), cfg)
    check("link: the higher-scoring box takes the shared prompt", out["assign"].tolist() == [-1.0, 0.0],
          str(out["assign"].tolist()))
    check("link: the decoy of another group stays unlifted", out["unlifted"].tolist() == [0.0, 1.0])
    out = pm.link_boxes(rows, torch.tensor([0.9, 0.5]), lab, pb, pc, K, T, (400, 240), cfg)
    check("link: swapping scores swaps the assignment; IoU 1 with its own projection",
          out["assign"].tolist() == [0.0, -1.0] and abs(out["iou_2d"][0] - 1.0) < 1e-6)

print(f"pro3d_reference: {len(fails)} failed")
sys.exit(1 if fails else 0)
PYEOF
