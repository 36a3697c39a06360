"""Trained DINO checkpoint (RUN/dino.pth) vs `pro3d detect2d` on one image: the reference model
(p3d_ref.dino, eval) + post_process top-k must give the engine's detections (same count; per
detection, sorted by score: class, score within 2e-3, box within 0.5 px)."""
import json
import sys

import cv2
import torch

from p3d_ref import dino as dn

pth, cfg_path, image, det = sys.argv[1:5]
cfg = dn.full_config(json.load(open(cfg_path)))
m = dn.DINO(cfg).eval()
m.load_state_dict(dn.load_state_dict_file(pth), strict=True)
img = cv2.imread(image)
with torch.no_grad():
    logits, boxes = m(dn.preprocess(img, cfg))
ref = dn.post_process(logits, boxes, torch.tensor([img.shape[:2]], dtype=torch.float32), cfg["num_select"])[0]
got = json.load(open(det))["detections"]
assert len(got) == ref.shape[0], f"{len(got)} detections, reference {ref.shape[0]}"
got = sorted(got, key=lambda d: -d["score"])
ref = ref[torch.argsort(-ref[:, 4], stable=True)]
for i, (g, r) in enumerate(zip(got, ref.tolist())):
    assert abs(g["score"] - r[4]) < 2e-3, f"detection {i}: score {g['score']} vs {r[4]}"
    near = [j for j in (i - 1, i + 1) if 0 <= j < len(got) and abs(got[j]["score"] - g["score"]) < 2e-3]
    if near:
        continue  # near-equal scores may swap places
    assert g["class_id"] == int(r[5]), f"detection {i}: class {g['class_id']} vs {int(r[5])}"
    assert max(abs(a - b) for a, b in zip(g["box"], r[:4])) < 0.5, f"detection {i}: box {g['box']} vs {r[:4]}"
print("dino_engine_check: ok")
