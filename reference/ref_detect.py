#!/usr/bin/python3
"""The reference (PyTorch) counterpart of `pro3d detect --list` on exported weights, for comparing
the engine's AP with the reference's on the same frames (docs/models.md):

  PYTHONPATH=reference /usr/bin/python3 reference/ref_detect.py --weights W.safetensors --list L.txt --out DIR
      [--detector2d DINO.safetensors | (prompts as the list's third column: a prompts file or a
      `pro3d detect` output JSON)] [--prior DAY.png [--prior-night N.png]]
      [--night-luma 60] [--score-thresh-2d 0.3]

Writes DIR/<stem>.txt, KITTI lines as the engine's label export (docs/pro3d.md "The frame
pipeline"; BEVHeight weights: docs/bevheight-io.md; a use_prior model, Pro3D or BEVHeight w/
scene prior, takes --prior): BEVHeight preprocessing of frame and prior,
DINO detections (score >= cut, classes mapped to the prompt classes by name, boxes with no area
in the image dropped) or the prompt file, clipped; Pro3D / BEVHeight forward, decode, the export
cut and class map of the weights' label_export metadata, the 2D <-> 3D link (a linked box takes
its prompt's type). DAIR calibration only (INTR.json,L2C.json). Bad input: one line, exit 2."""
import argparse
import json
import os
import re
import sys

import cv2
import numpy as np
import torch

from p3d_ref import bev_geom as bg
from p3d_ref import bev_model as bm
from p3d_ref import dino as D
from p3d_ref import pro3d_model as pm
from p3d_ref import st
from p3d_ref import train_data as td
from p3d_ref.graphs import bev as gbev

CYCLISTS = ("cyclist", "tricyclist", "motorcyclist", "barrowlist")


def die(msg):
    print(f"ref_detect: {msg}", file=sys.stderr)
    sys.exit(2)


def tensor(v):
    """A stored array as the model's tensor: F16 storage widened to float32 (as the engine does)."""
    t = torch.from_numpy(np.array(v))
    return t.float() if t.is_floating_point() else t


def load_model(path):
    ts, meta = st.load(path)
    graph, cfg = meta.get("graph"), json.loads(meta["config"])
    if graph == "pro3d":
        model = pm.Pro3D(cfg).eval()
    elif graph == "bevheight":
        model = bm.BEVHeight(cfg).eval()
    else:
        die(f"{path}: graph '{graph}' is not a 3D model")
    model.load_state_dict({k: tensor(v) for k, v in ts.items()}, strict=True)
    pre = json.loads(meta.get("preprocess", "{}"))
    le = json.loads(meta.get("label_export", "{}"))
    cmap = dict(bg.DAIR_MAP)
    if graph == "pro3d":
        cmap.update({c: "Cyclist" for c in CYCLISTS}, vehicle="Car")
    cmap = le.get("class_map", cmap)
    return graph, model, model.cfg if graph == "pro3d" else cfg, tuple(pre.get("src_dim", (1080, 1920))), \
        float(le.get("score_threshold", 0.45)), cmap


def load_dino(path):
    ts, meta = st.load(path)
    cfg = json.loads(meta["config"])
    m = D.DINO(cfg).eval()
    sd = {k: tensor(v) for k, v in ts.items()}
    # export_dino keeps one copy of the decoder's shared class / box heads (index 0): tie them back
    for k in m.state_dict():
        if k not in sd:
            src = re.sub(r"^(?:transformer\.decoder\.)?(bbox_embed|class_embed)\.\d+\.", r"\1.0.", k)
            if src in sd:
                sd[k] = sd[src]
    m.load_state_dict(sd, strict=True)
    return m, D.full_config(cfg)


def read_list(path):
    out = []
    base = os.path.dirname(os.path.abspath(path))
    for n, line in enumerate(open(path), 1):
        line = line.split("#")[0].strip()
        if not line:
            continue
        f = line.split()
        if len(f) not in (2, 3):
            die(f"{path}:{n}: expected 'IMAGE CALIB [PROMPTS]'")
        f = [p if os.path.isabs(p) else os.path.join(base, p) for p in f[:1]] + \
            [",".join(p if os.path.isabs(p) else os.path.join(base, p) for p in f[1].split(","))] + \
            [p if os.path.isabs(p) else os.path.join(base, p) for p in f[2:]]
        out.append(f)
    return out


def calib(spec):
    parts = spec.split(",")
    if len(parts) != 2:
        die(f"{spec}: expected DAIR INTR.json,L2C.json")
    info = {"calib_camera_intrinsic_path": parts[0], "calib_virtuallidar_to_camera_path": parts[1]}
    try:
        return td.read_calib("/", info)
    except td.DataError as e:
        die(str(e))


def mats_of(K, T, src_hw, final_hw):
    cm = bg.camera_mats(K, T)
    ida = bg.test_time_aug(src_hw, final_hw)[3]
    rep = lambda t: torch.as_tensor(t).reshape(1, 1, 1, 4, 4)  # noqa: E731
    return {"sensor2ego_mats": rep(cm["sensor2ego"]), "intrin_mats": rep(cm["intrin"]), "ida_mats": rep(ida),
            "sensor2virtual_mats": rep(cm["sensor2virtual"]),
            "reference_heights": cm["reference_height"].reshape(1, 1, 1), "bda_mat": torch.eye(4).reshape(1, 4, 4)}, ida


def detections(dino, dcfg, img, thr, pcs):
    H, W = img.shape[:2]
    logits, boxes = dino(D.preprocess(img, dcfg))
    det = D.post_process(logits, boxes, torch.tensor([[H, W]]), dcfg["num_select"])[0]
    names = dcfg["class_names"]
    pb, pc = [], []
    for r in det.tolist():
        if r[4] < thr or names[int(r[5])] not in pcs:
            continue
        x0, y0, x1, y1 = max(r[0], 0.0), max(r[1], 0.0), min(r[2], float(W)), min(r[3], float(H))
        if x1 > x0 and y1 > y0:
            pb.append([x0, y0, x1, y1])
            pc.append(pcs.index(names[int(r[5])]))
    return torch.tensor(pb, dtype=torch.float32).reshape(-1, 4), torch.tensor(pc, dtype=torch.float32)


def prompt_file(path, pcs, W, H):
    """A prompts file (docs/pro3d.md 'Prompts') or a `pro3d detect` output JSON (its "prompts":
    the prompts that run used, already clipped)."""
    try:
        js = json.load(open(path))
    except (OSError, ValueError) as e:
        die(f"{path}: cannot read the prompts ({e})")
    if isinstance(js, dict) and "prompts" in js:
        entries = [(p["box"], int(p["class_id"]), p["score"]) for p in js["prompts"]]
    else:
        entries = td.read_prompt_file(path, pcs)
    pb, pc = [], []
    for box, cls, _ in entries:
        pb.append([max(box[0], 0.0), max(box[1], 0.0), min(box[2], float(W)), min(box[3], float(H))])
        pc.append(cls)
    return torch.tensor(pb, dtype=torch.float32).reshape(-1, 4), torch.tensor(pc, dtype=torch.float32)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--weights", required=True)
    ap.add_argument("--list", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--detector2d")
    ap.add_argument("--prior")
    ap.add_argument("--prior-night")
    ap.add_argument("--night-luma", type=float, default=60.0)
    ap.add_argument("--score-thresh-2d", type=float, default=0.3)
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    graph, model, cfg, src_hw, thr, cmap = load_model(a.weights)
    final_hw = (cfg["final_h"], cfg["final_w"])
    dino = load_dino(a.detector2d) if a.detector2d else None
    priors = {k: td.read_image(p) for k, p in (("day", a.prior), ("night", a.prior_night)) if p}
    os.makedirs(a.out, exist_ok=True)
    heads = [c for t in cfg["tasks"] for c in t]
    for fr in read_list(a.list):
        try:
            img = td.read_image(fr[0])
        except td.DataError as e:
            die(str(e))
        H, W = img.shape[:2]
        if (H, W) != src_hw:
            die(f"{fr[0]}: image is {W}x{H}, the model expects {src_hw[1]}x{src_hw[0]}")
        K, T = calib(fr[1])
        mats, ida = mats_of(K, T, src_hw, final_hw)
        x = bg.preprocess_image(img, src_hw, final_hw).unsqueeze(0)
        prior = None
        if cfg.get("use_prior", False):  # Pro3D, BEVHeight w/ scene prior: the day / night prior by luma
            if "day" not in priors:
                die(f"{a.weights}: the model uses a scene prior (use_prior); give --prior")
            night = "night" in priors and cv2.cvtColor(img, cv2.COLOR_BGR2GRAY).mean() < a.night_luma
            prior = bg.preprocess_image(priors["night" if night else "day"], src_hw, final_hw).unsqueeze(0)
        elif priors:
            die(f"{a.weights}: the model takes no scene prior (no use_prior)")
        with torch.no_grad():
            if graph == "bevheight":
                boxes, scores, labels = bg.get_bboxes(model(x, mats, prior=prior), bm.decode_cfg(cfg))[0]
                pb = None
            else:
                pcs = cfg["prompt_classes"]
                pb, pc = (prompt_file(fr[2], pcs, W, H) if len(fr) == 3 else detections(*dino, img, a.score_thresh_2d, pcs))
                r = model(x, prior, mats, pm.prompts_to_network(pb, ida), pc)
                boxes, scores, labels = r["boxes"], r["scores"], r["labels"]
        keep = [i for i in range(scores.shape[0]) if float(scores[i]) > thr and heads[int(labels[i])] in cmap]
        rows = gbev.box_rows(boxes, scores, labels)[keep]
        lines = bg.kitti_lines(rows[:, :9].double().numpy(), rows[:, 9].numpy(), rows[:, 10].numpy(), K, T, (W, H),
                               thr, class_names=heads, class_map=cmap)
        if graph == "pro3d" and rows.shape[0]:
            bp = r["prompt"][keep] if cfg["fusion_mode"] == "per_prompt" else None
            link = pm.link_boxes(rows[:, :9], rows[:, 9], rows[:, 10].long(), pb, pc, torch.from_numpy(K).float(),
                                 torch.from_numpy(T).float(), (W, H), cfg, bp)
            for i, k in enumerate(link["assign"]):
                if k >= 0 and pcs[int(pc[int(k)])] in cmap:
                    lines[i] = " ".join([cmap[pcs[int(pc[int(k)])]]] + lines[i].split()[1:])
        stem = os.path.splitext(os.path.basename(fr[0]))[0]
        with open(os.path.join(a.out, stem + ".txt"), "w") as fh:
            fh.write("".join(ln + "\n" for ln in lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
