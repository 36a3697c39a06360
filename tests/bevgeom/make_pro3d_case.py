#!/usr/bin/python3
"""Builds an end-to-end case for tests/pro3d_cli_detect.sh in OUT_DIR (the Pro3D analog of
tests/bevgeom/make_detect_case.py): a tiny randomised Pro3D (pro3d_tiny with use_prior) saved as a
fake Lightning checkpoint and exported through reference/p3d_ref/export_pro3d.py twice, joint
(tiny_joint.safetensors) and per_prompt (tiny_pp.safetensors); a frame PNG and a scene-prior PNG;
DAIR calibration JSONs; a prompts JSON (class_name form, one box partly outside the image); and the
reference pipeline's results, expected_{joint,pp}.txt (KITTI lines) and expected_{joint,pp}.json
(per line: prompt index and unsupported flag; the unlifted prompt indices).

Reference pipeline (the engine's frame pipeline, docs/pro3d.md "The frame pipeline"):
Pillow bicubic resize + crop + mmcv normalisation of frame and prior (p3d_ref.bev_geom
.preprocess_image); prompts clipped to the image, mapped through the ida (pro3d_model
.prompts_to_network); Pro3D.forward (joint: all decoded boxes; per_prompt: the top-1 boxes); the
export cut (score > label_export.score_threshold, head class in the class map); link_boxes on the
exported boxes in original pixels; KITTI type = the linked prompt's class through the class map,
an unsupported box keeps its head class's (per_prompt too: its box keeps its prompt index but,
below link_iou, is not linked).

The metadata label_export carries a class map where the prompt classes have their own KITTI types
(truck -> Truck, ...), so a linked box's type differs from its head's (vehicle -> Car).

Conditioning: a draw (model seed, image, prompts) is rejected when a decision sits near its
threshold (p3d_ref/graphs/pro3d.py: decode_well_conditioned, per_prompt_well_conditioned,
link_well_conditioned), when a box score lies within 1e-3 of the export cut, or when two linked
candidates' scores (greedy order) differ by < 1e-3."""
import json
import os
import sys

import cv2
import numpy as np
import torch

from p3d_ref import bev_geom as bg
from p3d_ref import bev_model as bm
from p3d_ref import export_pro3d
from p3d_ref import pro3d_model as pm
from p3d_ref import st
from p3d_ref.graphs import bev as gbev
from p3d_ref.graphs import pro3d as gp

out = sys.argv[1]
os.makedirs(out, exist_ok=True)
torch.set_num_threads(1)
THR = 0.5  # export cut (metadata label_export)
FINAL_HW = (64, 128)
SRC_HW = (84, 160)  # resize 0.8 -> 128x67, crop y0 = 3
CLASS_MAP = {"vehicle": "Car", "cyclist": "Cyclist", "pedestrian": "Pedestrian", "car": "Car", "van": "Van",
             "truck": "Truck", "bus": "Bus", "tricyclist": "Tricyclist", "motorcyclist": "Motorcyclist",
             "barrowlist": "Barrowlist"}
CAM = dict(gbev.SMALL)
H, W = SRC_HW
K = np.array([[CAM["focal"], 0, W / 2], [0, CAM["focal"], H / 2], [0, 0, 1]], dtype=np.float64)
L2C = gbev.synthetic_lidar2cam(CAM)
_, _, _, IDA = bg.test_time_aug(SRC_HW, FINAL_HW)
cm = bg.camera_mats(K, L2C)
rep = lambda t: t.reshape(1, 1, 1, 4, 4)  # noqa: E731
MATS = {"sensor2ego_mats": rep(cm["sensor2ego"]), "intrin_mats": rep(cm["intrin"]), "ida_mats": rep(IDA),
        "sensor2virtual_mats": rep(cm["sensor2virtual"]), "reference_heights": cm["reference_height"].reshape(1, 1, 1),
        "bda_mat": torch.eye(4).reshape(1, 4, 4)}
CFG = dict(pm.PRO3D_TINY, final_h=FINAL_HW[0], final_w=FINAL_HW[1], use_prior=True,
           max_num=500)  # > the 16x16 heatmap cells: no top-k cut among near-zero scores
MC = {m: pm.make_config(dict(CFG, fusion_mode=m)) for m in ("joint", "per_prompt")}
HEADS = pm.head_classes(MC["joint"])
GLAB = pm.group_labels(MC["joint"])
PCLS = MC["joint"]["prompt_classes"]


REASONS = {}


def why(reason):
    REASONS[reason] = REASONS.get(reason, 0) + 1
    return False


def image(rng):
    yy, xx = np.mgrid[0:H, 0:W]
    img = np.stack([xx * 255 // W, yy * 255 // H, (xx * yy) % 256], -1).astype(np.float64)
    return np.clip(img + rng.normal(0, 40, img.shape), 0, 255).astype(np.uint8)


def net_input(bgr):
    return bg.preprocess_image(bgr, SRC_HW, FINAL_HW).unsqueeze(0)


def clip(pb):
    c = pb.clone()
    c[:, 0::2] = c[:, 0::2].clamp(0, W)
    c[:, 1::2] = c[:, 1::2].clamp(0, H)
    return c


def run(model, mode, x, prior, prompts, classes, taps=None):
    """Reference frame pipeline -> (exported rows [N, 11], link dict, lines, info) or None if the
    draw is ill-conditioned."""
    model.cfg = MC[mode]
    pc = clip(prompts)
    with torch.no_grad():
        res = model(x, prior, MATS, pm.prompts_to_network(pc, IDA), classes, taps)
    preds = [res["preds"]] if mode == "joint" else res["preds"]
    ok = all(gp.decode_well_conditioned(p, MC[mode]) for p in preds) or why(mode + " decode")
    if mode == "per_prompt":
        ok = ok and (gp.per_prompt_well_conditioned(taps, classes, MC[mode]) or why("top-1"))
    s = res["scores"].double()
    if bool(((s - THR).abs() < 1e-3).any()):
        ok = why("export cut")
    keep = [i for i in range(s.shape[0]) if float(s[i]) > THR and HEADS[int(res["labels"][i])] in CLASS_MAP]
    rows = gbev.box_rows(res["boxes"], res["scores"], res["labels"])[keep]
    bp = res["prompt"][keep] if mode == "per_prompt" else None
    link = pm.link_boxes(rows[:, :9], rows[:, 9], rows[:, 10].long(), pc, classes, torch.from_numpy(K).float(),
                         torch.from_numpy(L2C).float(), (W, H), MC[mode], bp)
    if rows.shape[0] and not gp.link_well_conditioned(link, rows, classes, MC[mode], bp):
        ok = why(mode + " link")
    if mode == "joint":  # greedy order: boxes that have a candidate prompt must not tie in score
        cand = [i for i in range(rows.shape[0]) if any(link["iou"][i, k] >= MC[mode]["link_iou"] - 0.03
                                                      and GLAB[int(classes[k])] == int(rows[i, 10])
                                                      for k in range(classes.shape[0]))]
        sc = sorted(float(rows[i, 9]) for i in cand)
        if any(b - a < 1e-3 for a, b in zip(sc, sc[1:])):
            ok = why("greedy order")
    lines = bg.kitti_lines(rows[:, :9].double().numpy(), rows[:, 9].numpy(), rows[:, 10].numpy(), K, L2C, (W, H), THR,
                           class_names=HEADS, class_map=CLASS_MAP)
    prompt_of = [int(v) for v in (bp.tolist() if bp is not None else link["assign"])]
    unsup = [bool(v < 0) for v in link["assign"]]
    for i, ln in enumerate(lines):
        if not unsup[i]:
            lines[i] = " ".join([CLASS_MAP[PCLS[int(classes[prompt_of[i]])]]] + ln.split()[1:])
    info = {"prompt": prompt_of, "unsupported": unsup,
            "unlifted": [k for k in range(classes.shape[0]) if link["unlifted"][k]],
            "num_decoded": int(s.shape[0]), "iou_2d": [float(v) for v in link["iou_2d"]],
            "prompts": [{"box": [float(v) for v in b], "class_id": int(c)} for b, c in zip(pc.tolist(), classes)]}
    return (rows, link, lines, info) if ok and len(lines) == rows.shape[0] else None


def prompts_from(rows, rng):
    """Prompts made from the projections of exported boxes (jittered), plus one random box partly
    outside the image and one elsewhere; classes of the box's group, preferring a type that differs
    from the head's."""
    P = np.concatenate([K, np.zeros((3, 1))], 1)
    boxes, cls = [], []
    for r in rows[:4]:
        b = np.array(bg.box_image_rect(r.double().numpy(), P, L2C, (W, H)))
        wh = np.array([b[2] - b[0], b[3] - b[1]] * 2)
        if wh[0] < 2 or wh[1] < 2:
            continue
        boxes.append(b + rng.normal(0, 0.04, 4) * wh)
        members = [k for k in range(len(PCLS)) if GLAB[k] == int(r[10])]
        finer = [k for k in members if CLASS_MAP[PCLS[k]] != CLASS_MAP[HEADS[int(r[10])]]]
        cls.append(int(rng.choice(finer or members)))
    x0 = rng.uniform(-30, -5)
    boxes.append(np.array([x0, rng.uniform(10, 40), x0 + rng.uniform(25, 45), rng.uniform(55, 80)]))
    cls.append(int(rng.integers(0, len(PCLS))))
    x0 = rng.uniform(W * 0.3, W * 0.7)
    boxes.append(np.array([x0, 5.0, x0 + 20.0, 30.0]))
    cls.append(int(rng.integers(0, len(PCLS))))
    order = rng.permutation(len(boxes))
    return (torch.tensor(np.array(boxes)[order], dtype=torch.float32),
            torch.tensor(np.array(cls)[order], dtype=torch.float32))


def draw(seed):
    rng = np.random.default_rng(seed)
    model = pm.randomize_(pm.Pro3D(MC["joint"]), seed).eval()
    frame, prior_img = image(rng), image(rng)
    x, prior = net_input(frame), net_input(prior_img)
    g = torch.Generator().manual_seed(seed)
    gbev.calibrate_camera_bn_(model.backbone.height_net.bn, bm.camera_vector(MATS), g)
    pb = torch.tensor([[20.0, 20.0, 60.0, 50.0], [90.0, 30.0, 130.0, 70.0], [-10.0, 40.0, 30.0, 80.0]])
    pc = torch.tensor([0.0, 4.0, 5.0])
    with torch.no_grad():
        res = model(x, prior, MATS, pm.prompts_to_network(clip(pb), IDA), pc)
    gbev.rescale_heads_(model.head.task_heads, res["preds"])
    for h in model.head.task_heads:  # heatmap logits around -4: a handful of boxes over the cut
        h.heatmap[1].bias.data.sub_(3.0)
    with torch.no_grad():
        res = model(x, prior, MATS, pm.prompts_to_network(clip(pb), IDA), pc)
    s = res["scores"]
    rows = gbev.box_rows(res["boxes"], s, res["labels"])[s > THR]
    for _ in range(3):  # prompts near the 3D boxes, re-run (the prompts move the boxes a little)
        if rows.shape[0] == 0:
            return None
        pb, pc = prompts_from(rows, rng)
        if not 3 <= pb.shape[0] <= 6:
            return None
        j = run(model, "joint", x, prior, pb, pc)
        if j is None:
            rows = gbev.box_rows(res["boxes"], s, res["labels"])[s > THR]
            continue
        rows = j[0]
        linked = sum(not u for u in j[3]["unsupported"])
        if not (2 <= len(j[2]) <= 20 and linked >= 1 and len(j[3]["unlifted"]) >= 1):
            why(f"joint: {len(j[2])} lines, {linked} linked")
            continue
        pp = run(model, "per_prompt", x, prior, pb, pc, {})
        if pp is None or not pp[2]:
            why("per_prompt")
            continue
        return model, frame, prior_img, pb, pc, j, pp
    return None


for seed in range(1, int(os.environ.get('P3D_CASE_SEEDS', '100'))):
    case = draw(seed)
    if case is not None:
        break
else:
    raise SystemExit(f"make_pro3d_case: no well-conditioned draw ({REASONS})")
model, frame, prior_img, pb, pc, joint, pp = case
cv2.imwrite(f"{out}/000007.png", frame)
cv2.imwrite(f"{out}/prior.png", prior_img)
# the written files give the same network input (lossless PNG)
assert np.array_equal(cv2.imread(f"{out}/000007.png"), frame) and np.array_equal(cv2.imread(f"{out}/prior.png"), prior_img)
json.dump({"cam_K": [float(v) for v in K.flatten()], "cam_D": [0, 0, 0, 0, 0]}, open(f"{out}/intr.json", "w"))
json.dump({"rotation": L2C[:3, :3].tolist(), "translation": L2C[:3, 3:].tolist()}, open(f"{out}/l2c.json", "w"))
dets = [{"box": [float(v) for v in b], "class_name": PCLS[int(c)], "score": 0.9} for b, c in zip(pb.tolist(), pc)]
json.dump({"detections": dets}, open(f"{out}/prompts.json", "w"), indent=1)
torch.save({"state_dict": {"model." + k: v for k, v in model.state_dict().items()}}, f"{out}/tiny.ckpt")
for mode, name, res in (("joint", "joint", joint), ("per_prompt", "pp", pp)):
    path = f"{out}/tiny_{name}.safetensors"
    export_pro3d.export(f"{out}/tiny.ckpt", dict(CFG, preset="pro3d_tiny", fusion_mode=mode), path)
    tensors, meta = st.load(path)
    meta["preprocess"] = json.dumps({"src_dim": list(SRC_HW)})
    meta["label_export"] = json.dumps({"score_threshold": THR, "class_map": CLASS_MAP})
    st.save(path, tensors, meta)
    open(f"{out}/expected_{name}.txt", "w").write("".join(ln + "\n" for ln in res[2]))
    json.dump(res[3], open(f"{out}/expected_{name}.json", "w"))
    print(f"{name}: {len(res[2])} lines, prompts {res[3]['prompt']}, unsupported {res[3]['unsupported']}, "
          f"unlifted {res[3]['unlifted']} (seed {seed})")
