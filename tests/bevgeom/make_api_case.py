#!/usr/bin/python3
"""Builds the inputs of the public-API tests and the soak bench (tests/test_api_concurrency.cpp,
bench/bench_soak.cpp) in OUT_DIR: a tiny randomised Pro3D (pro3d_tiny, 160x84 source, 128x64
network input) exported through reference/p3d_ref/export_pro3d.py three times:
  tiny_joint.safetensors  joint fusion, no scene prior
  tiny_pp.safetensors     per-prompt fusion, no scene prior
  tiny_prior.safetensors  joint fusion with a scene prior (prior.png)
three different frames frame0.png .. frame2.png with their prompts prompts0.json .. prompts2.json,
and DAIR calibration JSONs (intr.json, l2c.json). The export cut is low (0.05), so frames export
boxes. No expected values: the tests compare engine runs with each other (threads, instances,
frames over time); the reference comparison is tests/pro3d_cli_detect.sh.
Run from the repo root: PYTHONPATH=reference /usr/bin/python3 tests/bevgeom/make_api_case.py OUT_DIR"""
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

out = sys.argv[1]
os.makedirs(out, exist_ok=True)
torch.set_num_threads(1)
FINAL_HW = (64, 128)
SRC_HW = (84, 160)
H, W = SRC_HW
CAM = dict(gbev.SMALL)
K = np.array([[CAM["focal"], 0, W / 2], [0, CAM["focal"], H / 2], [0, 0, 1]], dtype=np.float64)
L2C = gbev.synthetic_lidar2cam(CAM)
_, _, _, IDA = bg.test_time_aug(SRC_HW, FINAL_HW)
cm = bg.camera_mats(K, L2C)
rep = lambda t: t.reshape(1, 1, 1, 4, 4)  # noqa: E731
MATS = {"sensor2ego_mats": rep(cm["sensor2ego"]), "intrin_mats": rep(cm["intrin"]), "ida_mats": rep(IDA),
        "sensor2virtual_mats": rep(cm["sensor2virtual"]), "reference_heights": cm["reference_height"].reshape(1, 1, 1),
        "bda_mat": torch.eye(4).reshape(1, 4, 4)}
CLASS_MAP = {"vehicle": "Car", "cyclist": "Cyclist", "pedestrian": "Pedestrian", "car": "Car", "van": "Van",
             "truck": "Truck", "bus": "Bus", "tricyclist": "Tricyclist", "motorcyclist": "Motorcyclist",
             "barrowlist": "Barrowlist"}
rng = np.random.default_rng(11)


def image():
    yy, xx = np.mgrid[0:H, 0:W]
    img = np.stack([xx * 255 // W, yy * 255 // H, (xx * yy) % 256], -1).astype(np.float64)
    return np.clip(img + rng.normal(0, 40, img.shape), 0, 255).astype(np.uint8)


for use_prior, name in ((False, "noprior"), (True, "prior")):
    cfg = dict(pm.PRO3D_TINY, final_h=FINAL_HW[0], final_w=FINAL_HW[1], use_prior=use_prior, max_num=500)
    model = pm.randomize_(pm.Pro3D(pm.make_config(dict(cfg, fusion_mode="joint"))), 5 + use_prior).eval()
    gbev.calibrate_camera_bn_(model.backbone.height_net.bn, bm.camera_vector(MATS), torch.Generator().manual_seed(5))
    ckpt = f"{out}/tiny_{name}.ckpt"
    torch.save({"state_dict": {"model." + k: v for k, v in model.state_dict().items()}}, ckpt)
    modes = (("joint", "tiny_joint"), ("per_prompt", "tiny_pp")) if not use_prior else (("joint", "tiny_prior"),)
    for mode, stem in modes:
        path = f"{out}/{stem}.safetensors"
        export_pro3d.export(ckpt, dict(cfg, preset="pro3d_tiny", fusion_mode=mode), path)
        tensors, meta = st.load(path)
        meta["preprocess"] = json.dumps({"src_dim": list(SRC_HW)})
        meta["label_export"] = json.dumps({"score_threshold": 0.05, "class_map": CLASS_MAP})
        st.save(path, tensors, meta)
    os.remove(ckpt)

PCLS = pm.make_config(dict(pm.PRO3D_TINY, final_h=FINAL_HW[0], final_w=FINAL_HW[1]))["prompt_classes"]
for i in range(3):
    cv2.imwrite(f"{out}/frame{i}.png", image())
    dets = []
    for _ in range(4 + i):  # 4, 5, 6 prompts; one partly outside the image
        x0, y0 = rng.uniform(-10, W - 30), rng.uniform(5, H - 25)
        dets.append({"box": [float(x0), float(y0), float(x0 + rng.uniform(12, 40)), float(y0 + rng.uniform(10, 30))],
                     "class_name": PCLS[int(rng.integers(0, len(PCLS)))], "score": 0.9})
    json.dump({"detections": dets}, open(f"{out}/prompts{i}.json", "w"), indent=1)
cv2.imwrite(f"{out}/prior.png", image())
json.dump({"cam_K": [float(v) for v in K.flatten()], "cam_D": [0, 0, 0, 0, 0]}, open(f"{out}/intr.json", "w"))
json.dump({"rotation": L2C[:3, :3].tolist(), "translation": L2C[:3, 3:].tolist()}, open(f"{out}/l2c.json", "w"))
print(f"make_api_case: {out}")
