#!/usr/bin/python3
"""Builds an end-to-end case for tests/bev_cli_detect.sh in OUT_DIR: a tiny randomised BEVHeight
(the bev golden's SMALL config, calibrated so that heads give O(1) outputs) exported through
reference/export.py from a fake Lightning checkpoint, a PNG image, DAIR calibration JSONs, a list
file, and the reference pipeline's KITTI lines (expected.txt): OpenCV preprocessing -> model ->
get_bboxes -> kitti_lines."""
import json
import os
import sys


import cv2
import numpy as np
import torch

from p3d_ref import bev_geom as bg
from p3d_ref import bev_model as bm
from p3d_ref import export_bev
from p3d_ref import st
from p3d_ref.graphs import bev as gbev

out = sys.argv[1]
os.makedirs(out, exist_ok=True)
torch.manual_seed(0)
torch.set_num_threads(1)
THR = 0.2  # export cut (metadata label_export) so that the random model yields lines
final_hw = (64, 128)
cam_cfg = dict(gbev.SMALL)
mc = gbev.model_config(cam_cfg, [1, 3, *final_hw])
model = bm.randomize_(bm.BEVHeight(mc), 11).eval()
with torch.no_grad():
    gbev.calibrate_(model, mc, cam_cfg, 1, 11)
# the same synthetic camera as files: K of the original image (final * orig_scale), T_l2c
mats = gbev.synthetic_camera(cam_cfg, final_hw, 1)
s = cam_cfg["orig_scale"]
src_hw = (int(final_hw[0] * s), int(final_hw[1] * s))
K = mats["intrin_mats"][0, 0, 0, :3, :3].double().numpy()
l2c = np.linalg.inv(mats["sensor2ego_mats"][0, 0, 0].double().numpy())
json.dump({"cam_K": [float(v) for v in K.flatten()], "cam_D": [0, 0, 0, 0, 0]}, open(f"{out}/intr.json", "w"))
json.dump({"rotation": l2c[:3, :3].tolist(), "translation": l2c[:3, 3:].tolist()}, open(f"{out}/l2c.json", "w"))
# fake Lightning checkpoint -> export.py -> add the preprocessing / export metadata
torch.save({"state_dict": {"model." + k: v for k, v in model.state_dict().items()}}, f"{out}/tiny.ckpt")
cfg = dict(mc, preset="r101_256x256")
export_bev.export(f"{out}/tiny.ckpt", cfg, f"{out}/tiny.safetensors")  # what reference/export.py --ckpt runs
tensors, meta = st.load(f"{out}/tiny.safetensors")
meta["preprocess"] = json.dumps({"src_dim": list(src_hw)})
meta["label_export"] = json.dumps({"score_threshold": THR})
st.save(f"{out}/tiny.safetensors", tensors, meta)
# an image with structure (gradients + blobs), lossless
rng = np.random.default_rng(3)
yy, xx = np.mgrid[0:src_hw[0], 0:src_hw[1]]
img = np.stack([xx * 255 // src_hw[1], yy * 255 // src_hw[0], (xx * yy) % 256], -1).astype(np.float64)
img = np.clip(img + rng.normal(0, 30, img.shape), 0, 255).astype(np.uint8)
cv2.imwrite(f"{out}/000042.png", img)
open(f"{out}/list.txt", "w").write("# image calib\n000042.png intr.json,l2c.json\n\n000042.png intr.json,l2c.json\n")
# reference pipeline from the files
img = cv2.imread(f"{out}/000042.png")
x = bg.preprocess_image(img, src_hw, final_hw).unsqueeze(0)
cm = bg.camera_mats(K, l2c)
_, _, _, ida = bg.test_time_aug(src_hw, final_hw)
rep = lambda t: t.reshape(1, 1, 1, 4, 4)  # noqa: E731
m = {"sensor2ego_mats": rep(cm["sensor2ego"]), "intrin_mats": rep(cm["intrin"]), "ida_mats": rep(ida),
     "sensor2virtual_mats": rep(cm["sensor2virtual"]), "reference_heights": cm["reference_height"].reshape(1, 1, 1),
     "bda_mat": torch.eye(4).reshape(1, 4, 4)}
with torch.no_grad():
    preds = model(x, m)
    boxes, scores, labels = bg.get_bboxes(preds, gbev.decode_cfg(mc))[0]
names = [n for t in mc["tasks"] for n in t]
lines = bg.kitti_lines(boxes.double().numpy(), scores.numpy(), labels.numpy(), K, l2c, (src_hw[1], src_hw[0]), THR,
                       class_names=names)
open(f"{out}/expected.txt", "w").write("".join(ln + "\n" for ln in lines))
print(f"{len(lines)} expected lines, {boxes.shape[0]} decoded boxes")

# BEVHeight w/ scene prior (use_prior, 6-channel stem): tiny_prior.safetensors, a day and a night
# prior image (prior_day.png, prior_night.png: the frame's structure, shifted and darkened), and
# the reference lines with each (expected_prior_day.txt, expected_prior_night.txt).
mcp = dict(mc, use_prior=True)
mp = bm.randomize_(bm.BEVHeight(mcp), 12).eval()
day = np.clip(np.roll(img.astype(np.int32), 3, axis=1) * 0.8 + 20, 0, 255).astype(np.uint8)
night = (day // 4).astype(np.uint8)
cv2.imwrite(f"{out}/prior_day.png", day)
cv2.imwrite(f"{out}/prior_night.png", night)
pday = bg.preprocess_image(cv2.imread(f"{out}/prior_day.png"), src_hw, final_hw).unsqueeze(0)
pnight = bg.preprocess_image(cv2.imread(f"{out}/prior_night.png"), src_hw, final_hw).unsqueeze(0)
with torch.no_grad():
    gbev.calibrate_(mp, mcp, cam_cfg, 1, 12, pday)
torch.save({"state_dict": {"model." + k: v for k, v in mp.state_dict().items()}}, f"{out}/tiny_prior.ckpt")
export_bev.export(f"{out}/tiny_prior.ckpt", dict(mcp, preset="r101_256x256"), f"{out}/tiny_prior.safetensors")
tensors, meta = st.load(f"{out}/tiny_prior.safetensors")
assert json.loads(meta["config"])["use_prior"] is True
meta["preprocess"] = json.dumps({"src_dim": list(src_hw)})
meta["label_export"] = json.dumps({"score_threshold": THR})
st.save(f"{out}/tiny_prior.safetensors", tensors, meta)
for name, pr in (("day", pday), ("night", pnight)):
    with torch.no_grad():
        boxes, scores, labels = bg.get_bboxes(mp(x, m, prior=pr), gbev.decode_cfg(mcp))[0]
    lines = bg.kitti_lines(boxes.double().numpy(), scores.numpy(), labels.numpy(), K, l2c, (src_hw[1], src_hw[0]),
                           THR, class_names=names)
    open(f"{out}/expected_prior_{name}.txt", "w").write("".join(ln + "\n" for ln in lines))
    print(f"prior {name}: {len(lines)} expected lines, {boxes.shape[0]} decoded boxes")
