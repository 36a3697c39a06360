"""The baseline "proj. w/ class prior" in float64 numpy (docs/pro3d.md "Baseline: proj. w/ class
prior"; the engine: pro3d/models/pro3d/proj_prior.cpp). Each 2D prompt (original-image pixels)
is lifted through the ground plane with its class's size and yaw prior:

  q = ((x0 + x1) / 2, y1); r = K^-1 [q, 1]; ground n.X + d = 0 (camera frame, n up): t = -d / n.r,
  rejected when n.r >= 0, t <= 0 or the ground point is farther than max_range (horizontal);
  G, C (camera centre) -> ego; e = normalise((G - C).xy), phi = atan2(e);
  yaw = the class yaw (fixed) or phi (facing_camera);
  s = l/2 |cos(yaw - phi)| + w/2 |sin(yaw - phi)|; centre = G.xy + s e, z_bottom = G.z.

Boxes are rows [x y z_bottom w l h yaw] (the decoded box layout: dx = w across, dy = l along
yaw), written as KITTI lines by bev_geom.kitti_lines with the prompt's class as the label.

CLI (tests/proj_prior.sh): python3 -m p3d_ref.proj_prior INTR.json L2C.json PROMPTS.json W H
[--yaw-prior fixed|facing_camera] prints the KITTI lines.
"""
import json
import math
import sys

import numpy as np

from p3d_ref import bev_geom as bg

PROMPT_CLASSES = ["car", "truck", "van", "bus", "pedestrian", "cyclist", "tricyclist", "motorcyclist",
                  "barrowlist"]
# (w, l, h) metres: typical dimensions (docs/pro3d.md); yaw prior 0 (ego x axis)
PRIOR = {"car": (1.9, 4.5, 1.6), "van": (2.0, 5.0, 2.0), "truck": (2.6, 9.0, 3.2), "bus": (2.8, 11.0, 3.2),
         "pedestrian": (0.6, 0.6, 1.7), "cyclist": (0.8, 1.8, 1.6), "tricyclist": (0.8, 1.8, 1.6),
         "motorcyclist": (0.8, 1.8, 1.6), "barrowlist": (0.8, 1.8, 1.6)}
KITTI_MAP = {"car": "Car", "van": "Car", "truck": "Car", "bus": "Car", "pedestrian": "Pedestrian",
             "cyclist": "Cyclist", "tricyclist": "Cyclist", "motorcyclist": "Cyclist", "barrowlist": "Cyclist"}


def ground_plane_from_ego(lidar2cam):
    """DAIR rule: the ground is the ego plane z = 0; returns (n_up, d) in the camera frame."""
    T = np.asarray(lidar2cam, dtype=np.float64)
    n = T[:3, :3] @ np.array([0.0, 0.0, 1.0])
    d = -float(n @ T[:3, 3])
    return n / np.linalg.norm(n), d / np.linalg.norm(n)


def lift(box, cls, K, lidar2cam, denorm=None, yaw_prior="fixed", yaw=0.0, prior=PRIOR, max_range=250.0):
    """One prompt box (x0, y0, x1, y1) -> [x, y, z_bottom, w, l, h, yaw] (ego) or None."""
    K = np.asarray(K, dtype=np.float64)
    T = np.asarray(lidar2cam, dtype=np.float64)
    if denorm is None:
        n, d = ground_plane_from_ego(T)
    else:
        n, d = np.asarray(denorm[:3], dtype=np.float64), float(denorm[3])
        s = np.linalg.norm(n)
        n, d = n / s, d / s
    u, v = 0.5 * (box[0] + box[2]), box[3]
    r = np.linalg.solve(K, np.array([u, v, 1.0]))
    nr = float(n @ r)
    if not nr < 0:
        return None
    t = -d / nr
    if not (t > 0 and math.isfinite(t)):
        return None
    c2l = np.linalg.inv(T)
    g = c2l[:3, :3] @ (t * r) + c2l[:3, 3]
    c = c2l[:3, 3]
    e = g[:2] - c[:2]
    dist = float(np.hypot(e[0], e[1]))
    if not (dist > 1e-9) or dist > max_range:
        return None
    e = e / dist
    phi = math.atan2(e[1], e[0])
    w, l, h = prior[cls]
    yw = phi if yaw_prior == "facing_camera" else yaw
    s = 0.5 * l * abs(math.cos(yw - phi)) + 0.5 * w * abs(math.sin(yw - phi))
    return np.array([g[0] + s * e[0], g[1] + s * e[1], g[2], w, l, h, yw])


def kitti_lines(prompts, K, lidar2cam, img_wh, yaw_prior="fixed", score_thr=0.0):
    """prompts: [(box, class_name, score)] -> the KITTI lines of the lifted ones (prompt order)."""
    rows, scores, labels = [], [], []
    for box, cls, score in prompts:
        b = lift(box, cls, K, lidar2cam, yaw_prior=yaw_prior)
        if b is None:
            continue
        rows.append(np.concatenate([b, [0.0, 0.0]]))
        scores.append(score)
        labels.append(PROMPT_CLASSES.index(cls))
    if not rows:
        return []
    return bg.kitti_lines(np.stack(rows), np.array(scores, dtype=np.float32), np.array(labels), K, lidar2cam,
                          img_wh, score_thr, class_names=PROMPT_CLASSES, class_map=KITTI_MAP)


def _num(x):
    return float(x)


def main(argv):
    intr, l2c_path, prompts_path, W, H = argv[:5]
    yaw_prior = argv[argv.index("--yaw-prior") + 1] if "--yaw-prior" in argv else "fixed"
    K = np.array([_num(x) for x in json.load(open(intr))["cam_K"]]).reshape(3, 3)
    j = json.load(open(l2c_path))
    j = j.get("transform", j)
    T = np.eye(4)
    T[:3, :3] = np.array([[_num(x) for x in row] for row in j["rotation"]])
    T[:3, 3] = np.array([_num(x[0]) for x in j["translation"]])
    W, H = int(W), int(H)
    pj = json.load(open(prompts_path))
    dets = pj["detections"] if isinstance(pj, dict) else pj
    prompts = []
    for dd in dets:
        x0, y0, x1, y1 = [float(np.float32(v)) for v in dd["box"]]  # the engine keeps float32 boxes
        x0, x1 = min(max(x0, 0.0), W), min(max(x1, 0.0), W)
        y0, y1 = min(max(y0, 0.0), H), min(max(y1, 0.0), H)
        cls = dd["class_name"] if "class_name" in dd else PROMPT_CLASSES[int(dd["class_id"])]
        prompts.append(((x0, y0, x1, y1), cls, float(np.float32(dd.get("score", 1.0)))))
    for ln in kitti_lines(prompts, K, T, (W, H), yaw_prior):
        print(ln)


if __name__ == "__main__":
    main(sys.argv[1:])
