#!/usr/bin/python3
"""Reference side of bench_frame: one whole Pro3D frame at full size, the user's path end to end.

  bench_frame_ref.py prepare --dir D [--seed S] [--prompts 10]
      D/pro3d.safetensors  Pro3D pro3d_r101 (R101, 864x1536, 6-channel stem, d = 512, 256x256 BEV,
                           single-conv BEV encoder, functionality heads), random weights (seeded),
                           with the camera BN calibrated to the frame's camera and label_export;
      D/dino.safetensors   DINO R50 4-scale resized to 864x1536 (resize_short 864, resize_max 1536),
                           its classes named as the Pro3D prompt classes, random weights;
      D/frame.png, D/prior.png (1920x1080), D/intr.json + D/l2c.json (a DAIR-like camera),
      D/frame.json         {"score_threshold_2d": t, "prompts": K, "gflop": {...}}: t keeps the K
                           best 2D detections of the reference (midway between the K-th and the
                           K+1-th score); GFLOP of the 2D detector and of the 3D network, 2 per
                           multiply-add of every Conv2d / ConvTranspose2d / Linear (forward hooks).
  bench_frame_ref.py run --dir D [--threads 2] [--reps 3] [--warmup 1]
      times the same frame in the PyTorch reference, stage by stage as the engine's Result::timing
      (preprocess: both resizes + normalisation; detect2d: DINO + post-process + score cut;
      network: Pro3D forward incl. its box decoding; decode: the 2D<->3D link), prints one JSON line
      {"stages": {name: median ms}, "total_ms", "num_prompts", "num_boxes", "threads"}.

Run with PYTHONPATH=reference (the reference package p3d_ref); bench_frame sets it."""
import argparse
import json
import os
import statistics
import time

import cv2
import numpy as np
import torch
import torch.nn as nn

from p3d_ref import bev_geom as bg
from p3d_ref import bev_model as bm
from p3d_ref import dino as D
from p3d_ref import pro3d_model as pm
from p3d_ref import st
from p3d_ref.graphs import bev as gbev

SRC_HW = (1080, 1920)
CAM = {"cam_height": 6.0, "cam_pitch_deg": 12.0, "cam_yaw_deg": 3.0, "focal": 2180.0}
SCORE_3D = 0.3  # the paper's score cut
CLASS_MAP = {"vehicle": "Car", "cyclist": "Cyclist", "pedestrian": "Pedestrian", "car": "Car", "van": "Van",
             "truck": "Truck", "bus": "Bus", "tricyclist": "Tricyclist", "motorcyclist": "Motorcyclist",
             "barrowlist": "Barrowlist"}


def camera():
    h, w = SRC_HW
    K = np.array([[CAM["focal"], 0, w / 2], [0, CAM["focal"], h / 2], [0, 0, 1]], dtype=np.float64)
    return K, gbev.synthetic_lidar2cam(CAM)


def mats(cfg):
    K, l2c = camera()
    _, _, _, ida = bg.test_time_aug(SRC_HW, (cfg["final_h"], cfg["final_w"]))
    cm = bg.camera_mats(K, l2c)
    rep = lambda t: t.reshape(1, 1, 1, 4, 4)  # noqa: E731
    return {"sensor2ego_mats": rep(cm["sensor2ego"]), "intrin_mats": rep(cm["intrin"]), "ida_mats": rep(ida),
            "sensor2virtual_mats": rep(cm["sensor2virtual"]),
            "reference_heights": cm["reference_height"].reshape(1, 1, 1), "bda_mat": torch.eye(4).reshape(1, 4, 4)}, ida


def dino_config(prompt_classes):
    return {"num_classes": len(prompt_classes), "class_names": list(prompt_classes), "dn_labelbook_size":
            len(prompt_classes), "resize_short": SRC_HW[0] * 864 // 1080, "resize_max": 1536}


def scene(rng):
    """A road-like frame: sky/road gradient, lane marks, noise; the prior is the same scene
    without the "objects" (bright rectangles)."""
    h, w = SRC_HW
    yy, xx = np.mgrid[0:h, 0:w]
    base = np.stack([90 + 60 * yy / h, 100 + 50 * yy / h, 120 - 40 * yy / h], -1)
    base[(yy > h * 0.55) & ((xx // 40) % 9 == 0)] = 230
    prior = np.clip(base + rng.normal(0, 6, base.shape), 0, 255)
    frame = prior.copy()
    for _ in range(12):
        x0, y0 = int(rng.uniform(0, w - 200)), int(rng.uniform(h * 0.4, h - 150))
        frame[y0:y0 + int(rng.uniform(40, 150)), x0:x0 + int(rng.uniform(40, 200))] = rng.uniform(0, 255, 3)
    frame = np.clip(frame + rng.normal(0, 6, frame.shape), 0, 255)
    return frame.astype(np.uint8), prior.astype(np.uint8)


def load(d):
    ts, meta = st.load(os.path.join(d, "pro3d.safetensors"))
    cfg = json.loads(meta["config"])
    model = pm.Pro3D(cfg).eval()
    model.load_state_dict({k: torch.from_numpy(np.array(v)) for k, v in ts.items()}, strict=True)
    dts, dmeta = st.load(os.path.join(d, "dino.safetensors"))
    dcfg = json.loads(dmeta["config"])
    dino = D.DINO(dcfg).eval()
    dino.load_state_dict({k: torch.from_numpy(np.array(v)) for k, v in dts.items()}, strict=True)
    return model, cfg, dino, dcfg


def detect2d(dino, dcfg, frame):
    x = D.preprocess(frame, dcfg)
    logits, boxes = dino(x)
    return D.post_process(logits, boxes, torch.tensor([list(frame.shape[:2])]), dcfg["num_select"])[0]


def frame_pass(model, cfg, dino, dcfg, frame, prior, m, ida, thr2d, st_ms=None):
    """The reference frame; st_ms (dict of lists) gets the stage times."""
    def tick(name, t0):
        if st_ms is not None:
            st_ms.setdefault(name, []).append((time.perf_counter() - t0) * 1e3)
        return time.perf_counter()

    t = time.perf_counter()
    hw = (cfg["final_h"], cfg["final_w"])
    x = bg.preprocess_image(frame, SRC_HW, hw).unsqueeze(0)
    xp = bg.preprocess_image(prior, SRC_HW, hw).unsqueeze(0)
    xd = D.preprocess(frame, dcfg)
    t = tick("preprocess", t)
    logits, boxes = dino(xd)
    det = D.post_process(logits, boxes, torch.tensor([list(SRC_HW)]), dcfg["num_select"])[0]
    det = det[det[:, 4] > thr2d]
    pb = det[:, :4].clone()
    pb[:, 0::2] = pb[:, 0::2].clamp(0, SRC_HW[1])
    pb[:, 1::2] = pb[:, 1::2].clamp(0, SRC_HW[0])
    pc = det[:, 5]
    t = tick("detect2d", t)
    res = model(x, xp, m, pm.prompts_to_network(pb, ida), pc)
    t = tick("network", t)
    s = res["scores"]
    keep = s > SCORE_3D
    K, l2c = camera()
    rows = gbev.box_rows(res["boxes"], s, res["labels"])[keep]
    if rows.shape[0]:
        pm.link_boxes(rows[:, :9], rows[:, 9], rows[:, 10].long(), pb, pc, torch.from_numpy(K).float(),
                      torch.from_numpy(l2c).float(), (SRC_HW[1], SRC_HW[0]), cfg)
    tick("decode", t)
    return det, rows


def prepare(a):
    os.makedirs(a.dir, exist_ok=True)
    torch.set_num_threads(max(1, os.cpu_count() or 1))
    cfg = pm.make_config({"preset": "pro3d_r101"})
    model = pm.randomize_(pm.Pro3D(cfg), a.seed).eval()
    m, ida = mats(cfg)
    gbev.calibrate_camera_bn_(model.backbone.height_net.bn, bm.camera_vector(m), torch.Generator().manual_seed(a.seed))
    meta = {"graph": "pro3d", "config": json.dumps(cfg, sort_keys=True),
            "preprocess": json.dumps({"src_dim": list(SRC_HW)}),
            "label_export": json.dumps({"score_threshold": SCORE_3D, "class_map": CLASS_MAP})}
    st.save(os.path.join(a.dir, "pro3d.safetensors"), dict(model.state_dict()), meta)
    dino = D.DINO(dino_config(cfg["prompt_classes"])).eval()
    D.random_init(dino, a.seed + 7)
    st.save(os.path.join(a.dir, "dino.safetensors"), {k: v.contiguous() for k, v in dino.state_dict().items()},
            {"graph": "dino", "config": json.dumps(dino.cfg, sort_keys=True)})
    frame, prior = scene(np.random.default_rng(a.seed))
    cv2.imwrite(os.path.join(a.dir, "frame.png"), frame)
    cv2.imwrite(os.path.join(a.dir, "prior.png"), prior)
    K, l2c = camera()
    with open(os.path.join(a.dir, "intr.json"), "w") as f:
        json.dump({"cam_K": [float(v) for v in K.flatten()], "cam_D": [0, 0, 0, 0, 0]}, f)
    with open(os.path.join(a.dir, "l2c.json"), "w") as f:
        json.dump({"rotation": l2c[:3, :3].tolist(), "translation": l2c[:3, 3:].tolist()}, f)
    model, cfg, dino, dcfg = load(a.dir)  # what the engine reads
    with torch.no_grad():
        s = detect2d(dino, dcfg, frame)[:, 4].sort(descending=True).values
    k = min(a.prompts, s.shape[0] - 1)
    thr = float(s[k - 1] + s[k]) / 2
    count = [0.0]

    def hook(mod, i, o):
        if isinstance(mod, nn.ConvTranspose2d):
            count[0] += 2.0 * i[0].numel() * mod.out_channels // mod.groups * mod.kernel_size[0] * mod.kernel_size[1]
        elif isinstance(mod, nn.Conv2d):
            count[0] += 2.0 * o.numel() * mod.in_channels // mod.groups * mod.kernel_size[0] * mod.kernel_size[1]
        elif isinstance(mod, nn.Linear):
            count[0] += 2.0 * o.numel() * mod.in_features

    for mod in list(model.modules()) + list(dino.modules()):
        if isinstance(mod, (nn.Conv2d, nn.Linear)):
            mod.register_forward_hook(hook)
    with torch.no_grad():
        detect2d(dino, dcfg, frame)
        g2d = count[0] / 1e9
        count[0] = 0.0
        frame_pass(model, cfg, dino, dcfg, frame, prior, m, ida, thr)
        g3d = count[0] / 1e9 - g2d
    info = {"score_threshold_2d": thr, "prompts": k, "gflop": {"detect2d": g2d, "network": g3d}}
    with open(os.path.join(a.dir, "frame.json"), "w") as f:
        json.dump(info, f)
    print(json.dumps(dict(info, prepared=a.dir)))


def run(a):
    torch.set_num_threads(a.threads)
    model, cfg, dino, dcfg = load(a.dir)
    info = json.load(open(os.path.join(a.dir, "frame.json")))
    frame, prior = cv2.imread(os.path.join(a.dir, "frame.png")), cv2.imread(os.path.join(a.dir, "prior.png"))
    m, ida = mats(cfg)
    stages, totals = {}, []
    with torch.no_grad():
        for i in range(a.warmup + a.reps):
            sm = {} if i >= a.warmup else None
            t0 = time.perf_counter()
            det, rows = frame_pass(model, cfg, dino, dcfg, frame, prior, m, ida, info["score_threshold_2d"], sm)
            if sm is not None:
                totals.append((time.perf_counter() - t0) * 1e3)
                for n, v in sm.items():
                    stages.setdefault(n, []).extend(v)
    print(json.dumps({"stages": {n: statistics.median(v) for n, v in stages.items()},
                      "total_ms": statistics.median(totals), "num_prompts": int(det.shape[0]),
                      "num_boxes": int(rows.shape[0]), "threads": a.threads}))


def main():
    p = argparse.ArgumentParser()
    sub = p.add_subparsers(dest="cmd", required=True)
    q = sub.add_parser("prepare")
    q.add_argument("--dir", required=True)
    q.add_argument("--seed", type=int, default=0)
    q.add_argument("--prompts", type=int, default=10)
    r = sub.add_parser("run")
    r.add_argument("--dir", required=True)
    r.add_argument("--threads", type=int, default=2)
    r.add_argument("--reps", type=int, default=3)
    r.add_argument("--warmup", type=int, default=1)
    a = p.parse_args()
    prepare(a) if a.cmd == "prepare" else run(a)


if __name__ == "__main__":
    main()
