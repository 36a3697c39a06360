"""Golden graphs of the bevgeom area (BEVHeight's non-network half): preprocessing from a uint8
image, frustum + geometry + camera vector, voxel pooling, decode + circle NMS (as a set of rows),
KITTI label conversion. Cameras are synthetic roadside cameras drawn from the seed."""
import math

import numpy as np
import torch

from p3d_ref import bev_geom as bg
from p3d_ref.graphs import Graph


def synth_camera(rng, src_hw, fmt="dair"):
    """A pitched roadside camera: returns K (3x3), T_l2c (4x4) and, for rope3d, the denorm."""
    H, W = src_hw
    fx = float(rng.uniform(0.9, 1.3)) * W
    K = np.array([[fx, 0, W / 2 + rng.uniform(-0.05, 0.05) * W],
                  [0, fx * rng.uniform(0.98, 1.02), H / 2 + rng.uniform(-0.05, 0.05) * H], [0, 0, 1]])
    pitch = math.radians(rng.uniform(8, 20))
    yaw = math.radians(rng.uniform(-10, 10))
    roll = math.radians(rng.uniform(-2, 2))
    h = float(rng.uniform(5, 8))
    # camera axes in the ego frame (x forward, y left, z up) for a camera looking along +x, pitched down
    z = np.array([math.cos(pitch), 0, -math.sin(pitch)])
    x = np.array([0.0, -1.0, 0.0])
    y = np.cross(z, x)
    Rc2l = np.stack([x, y, z], 1)
    cy, sy = math.cos(yaw), math.sin(yaw)
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    cr, sr = math.cos(roll), math.sin(roll)
    Rroll = np.array([[cr, -sr, 0], [sr, cr, 0], [0, 0, 1]])  # about the camera's optical axis
    Rc2l = Rz @ Rc2l @ Rroll
    c2l = np.eye(4)
    c2l[:3, :3] = Rc2l
    c2l[:3, 3] = [rng.uniform(-1, 1), rng.uniform(-1, 1), h]
    l2c = np.linalg.inv(c2l)
    if fmt == "rope3d":
        up = Rc2l.T @ np.array([0, 0, 1.0])  # ego up in camera coordinates
        denorm = np.array([up[0], up[1], up[2], h])
        return K, bg.rope3d_lidar2cam(denorm), denorm
    return K, l2c, None


def _mats(K, l2c, denorm, ida, bda):
    m = bg.camera_mats(K, l2c, denorm)
    v = lambda t: t.view(1, 1, 4, 4)  # noqa: E731
    return m, v(m["sensor2ego"]), v(m["sensor2virtual"]), v(m["intrin"]), v(ida), m["reference_height"].view(1, 1), \
        bda.view(1, 4, 4)


def _ida(cfg):
    _, _, _, ida = bg.test_time_aug(cfg["src_hw"], cfg["final_dim"], cfg["bot_pct_lim"])
    return ida


def _bda(cfg):
    b = torch.eye(4)
    if cfg.get("bda_flip_x"):
        b[1, 1] = -1  # a BEV flip, as bda would do in training aug (tests the bda path)
    return b


# ---- preprocess ----

def run_preprocess(cfg, shape, seed):
    rng = np.random.default_rng(seed)
    H, W = cfg["src_hw"]
    yy, xx = np.mgrid[0:H, 0:W]
    img = np.stack([(xx * 255 / max(W - 1, 1)), (yy * 255 / max(H - 1, 1)), ((xx + yy) * 7) % 256], -1)
    img = np.clip(img + rng.normal(0, 25, img.shape), 0, 255).astype(np.uint8)
    out = bg.preprocess_image(img, tuple(cfg["src_hw"]), tuple(cfg["final_dim"]), cfg["bot_pct_lim"], cfg["mean"],
                              cfg["std"], cfg["bgr_quirk"], cfg["interp"])
    _, _, _, ida = bg.test_time_aug(cfg["src_hw"], cfg["final_dim"], cfg["bot_pct_lim"])
    # uint8 values are exact in float16: half the bytes of int32
    return {}, {"image": torch.from_numpy(img.astype(np.float16))}, {"img": out, "ida": ida}


PRE_DEFAULTS = dict(src_hw=[90, 160], final_dim=[72, 128], bot_pct_lim=[0.0, 0.0],
                    mean=[123.675, 116.28, 103.53], std=[58.395, 57.12, 57.375], bgr_quirk=True, interp="pil_bicubic")


# ---- geometry ----

GRID = dict(x_bound=[0.0, 51.2, 1.6], y_bound=[-25.6, 25.6, 1.6], z_bound=[-5.0, 3.0, 8.0],
            d_bound=[-2.0, 0.0, 12], final_dim=[64, 96], downsample_factor=8)
GEOM_DEFAULTS = dict(GRID, src_hw=[80, 120], bot_pct_lim=[0.0, 0.0], format="dair", bda_flip_x=False)


def _min_ray_elevation(K, l2c, ida, frustum):
    """Smallest |angle| (degrees) between a frustum pixel ray and the ground plane."""
    uv = torch.inverse(ida).double().numpy() @ frustum[0].reshape(-1, 4).double().numpy().T
    r = np.linalg.inv(K) @ np.stack([uv[0], uv[1], np.ones(uv.shape[1])])
    up = np.asarray(l2c)[:3, 2]
    s = (up @ r) / np.linalg.norm(r, axis=0)
    return float(np.degrees(np.abs(np.arcsin(s))).min())


def run_geometry(cfg, shape, seed):
    rng = np.random.default_rng(seed)
    ida, bda = _ida(cfg), _bda(cfg)
    frustum = bg.create_frustum(cfg["final_dim"], cfg["downsample_factor"], cfg["d_bound"])
    # Rays within 3 degrees of the horizon are ill-conditioned in float32 (points 100+ m away,
    # far outside any grid); redraw such cameras so elementwise tolerances stay meaningful.
    for _ in range(200):
        K, l2c, denorm = synth_camera(rng, cfg["src_hw"], cfg["format"])
        if _min_ray_elevation(K, l2c, ida, frustum) > 3.0:
            break
    m, s2e, s2v, intr, ida4, ref, bda4 = _mats(K, l2c, denorm, ida, bda)
    geom = bg.get_geometry(frustum, s2e, s2v, intr, ida4, ref, bda4)[0, 0]
    inputs = {"K": torch.tensor(K).float(), "lidar2cam": torch.tensor(l2c).float(), "ida": ida, "bda": bda}
    # float32 loses digits of T_l2c; the residual lets the engine rebuild the float64 value
    inputs["lidar2cam_f64_lo"] = torch.tensor(l2c - inputs["lidar2cam"].double().numpy()).float()
    if denorm is not None:
        inputs["denorm"] = torch.tensor(denorm).float()
    outs = {"frustum": frustum.contiguous(), "geom": geom.contiguous(),
            "mlp_input": bg.camera_mlp_input(s2e, intr, ida4, bda4)[0, 0],
            "sensor2ego": m["sensor2ego"], "sensor2virtual": m["sensor2virtual"],
            "reference_height": m["reference_height"].view(1)}
    return {}, inputs, outs


# ---- voxel pooling ----

POOL_DEFAULTS = dict(GRID, src_hw=[80, 120], bot_pct_lim=[0.0, 0.0], format="dair", bda_flip_x=False, channels=12)


def run_pool(cfg, shape, seed):
    rng = np.random.default_rng(seed)
    B = shape[0]
    ida, bda = _ida(cfg), _bda(cfg)
    frustum = bg.create_frustum(cfg["final_dim"], cfg["downsample_factor"], cfg["d_bound"])
    size, coord, num = bg.voxel_params(cfg["x_bound"], cfg["y_bound"], cfg["z_bound"])
    geoms = []
    for _ in range(B):  # one camera per batch item
        K, l2c, denorm = synth_camera(rng, cfg["src_hw"], cfg["format"])
        _, s2e, s2v, intr, ida4, ref, bda4 = _mats(K, l2c, denorm, ida, bda)
        geoms.append(bg.get_geometry(frustum, s2e, s2v, intr, ida4, ref, bda4)[0, 0])
    geom = torch.stack(geoms)                               # (B, D, H, W, 3)
    D, fH, fW = geom.shape[1:4]
    C = cfg["channels"]
    logits = torch.randn(B, D, fH, fW) * 2
    prob = logits.softmax(1)
    context = torch.randn(B, C, fH, fW)
    ids = bg.voxel_ids(geom, size, coord)                   # (B, D, H, W, 3)
    bev = torch.stack([bg.lift_and_pool(prob[b:b + 1], context[b:b + 1], ids[b:b + 1].unsqueeze(1), num)[0]
                       for b in range(B)])
    return {}, {"geom": geom, "prob": prob, "context": context}, {"voxel_ids": ids.long(), "bev": bev}


# ---- decode + NMS ----

DEC_DEFAULTS = dict(bg.DEFAULT_DECODE, max_num=60, bev_hw=[24, 32], pc_range_xy=[0.0, -6.4],
                    post_center_range=[0.0, -8.0, -10.0, 14.0, 8.0, 10.0], heat_mean=-2.0)


def make_heads(cfg, B, rng):
    H, W = cfg["bev_hw"]
    heads = []
    for n in cfg["task_classes"]:
        g = lambda k, s=1.0, m=0.0: torch.randn(B, k, H, W) * s + m  # noqa: E731
        heads.append(dict(reg=torch.rand(B, 2, H, W), height=g(1, 1.0, -1.0), dim=g(3, 0.5, 0.3),
                          rot=g(2), vel=g(2, 0.1), heatmap=g(n, 1.5, cfg["heat_mean"])))
    return heads


def run_decode(cfg, shape, seed):
    B = shape[0]
    heads = make_heads(cfg, B, None)
    res = bg.get_bboxes(heads, cfg)
    rows = []
    for b, (boxes, scores, labels) in enumerate(res):
        for i in range(boxes.shape[0]):
            rows.append(torch.cat([boxes[i], scores[i:i + 1], labels[i:i + 1].float(), torch.tensor([float(b)])]))
    out = torch.stack(rows) if rows else torch.zeros(0, 12)
    inputs = {}
    for t, h in enumerate(heads):
        for k, v in h.items():
            inputs[f"task{t}/{k}"] = v
    return {}, inputs, {"boxes": out}


# ---- KITTI labels ----

LAB_DEFAULTS = dict(src_hw=[1080, 1920], count=40, score_threshold=0.45)
KITTI_TYPES = ["Car", "Pedestrian", "Cyclist", "Bus"]


def run_labels(cfg, shape, seed):
    rng = np.random.default_rng(seed)
    K, l2c, _ = synth_camera(rng, cfg["src_hw"])
    n = cfg["count"]
    boxes = np.zeros((n, 9))
    boxes[:, 0] = rng.uniform(5, 80, n)
    boxes[:, 1] = rng.uniform(-30, 30, n)
    boxes[:, 2] = rng.uniform(-1.5, 0.5, n)
    boxes[:, 3] = rng.uniform(0.5, 2.5, n)
    boxes[:, 4] = rng.uniform(0.5, 6.0, n)
    boxes[:, 5] = rng.uniform(1.0, 3.5, n)
    boxes[:, 6] = rng.uniform(-math.pi, math.pi, n)
    boxes = torch.tensor(boxes).float()
    scores = torch.tensor(rng.uniform(0.2, 1.0, n)).float()
    labels = torch.tensor(rng.integers(0, 10, n)).int()
    lines = bg.kitti_lines(boxes.double().numpy(), scores.numpy(), labels.numpy(), K, l2c,
                           (cfg["src_hw"][1], cfg["src_hw"][0]), cfg["score_threshold"])
    rows = [[float(KITTI_TYPES.index(ln.split()[0]))] + [float(v) for v in ln.split()[3:]] for ln in lines]
    out = torch.tensor(rows).float() if rows else torch.zeros(0, 14)
    return {}, {"K": torch.tensor(K).float(), "lidar2cam": torch.tensor(l2c).float(),
                "lidar2cam_f64_lo": torch.tensor(l2c - torch.tensor(l2c).float().double().numpy()).float(),
                "boxes": boxes, "scores": scores, "labels": labels.long()}, {"kitti": out}


GRAPHS = {
    "bevgeom_preprocess": Graph(defaults=PRE_DEFAULTS, run=run_preprocess, input_shape="1,3,90,160",
                                tolerance={"atol": 1e-5, "rtol": 1e-6, "nmse": 1e-12,
                                           "outputs": {"ida": {"atol": 1e-7}}},
                                doc="uint8 image -> OpenCV resize/crop -> normalised [3, fH, fW] (+ ida)"),
    "bevgeom_geometry": Graph(defaults=GEOM_DEFAULTS, run=run_geometry, input_shape="1,3,80,120",
                              tolerance={"atol": 2e-3, "rtol": 2e-4, "nmse": 1e-9,
                                         "outputs": {"frustum": {"atol": 0, "rtol": 0},
                                                     "mlp_input": {"atol": 1e-4, "rtol": 1e-6},
                                                     "sensor2ego": {"atol": 1e-5, "rtol": 1e-6},
                                                     "sensor2virtual": {"atol": 1e-5, "rtol": 0},
                                                     "reference_height": {"atol": 1e-5, "rtol": 1e-6}}},
                              doc="synthetic roadside camera -> frustum, ego geometry, 27-D camera vector"),
    "bevgeom_voxel_pool": Graph(defaults=POOL_DEFAULTS, run=run_pool, input_shape="2,12,8,12",
                                tolerance={"atol": 1e-5, "rtol": 1e-5, "nmse": 1e-11,
                                           "outputs": {"voxel_ids": {"atol": 0, "rtol": 0}}},
                                doc="reference geometry + height probs + context -> voxel ids, BEV (B, C, Y, X)"),
    "bevgeom_decode": Graph(defaults=DEC_DEFAULTS, run=run_decode, input_shape="2,1,24,32",
                            tolerance={"mode": "rows", "atol": 2e-5, "rtol": 2e-5, "nmse": 1e-9},
                            doc="6 random task heads -> decoded + circle-NMS boxes as a set of rows "
                                "[x y z_bottom dx dy dz yaw vx vy score label batch]"),
    "bevgeom_labels": Graph(defaults=LAB_DEFAULTS, run=run_labels, input_shape="1,1,1,9",
                            tolerance={"mode": "rows", "atol": 1.5e-4, "rtol": 1e-7, "nmse": 1e-9},
                            doc="ego boxes -> KITTI label rows [type alpha x1 y1 x2 y2 h w l x y z ry score]"),
}
