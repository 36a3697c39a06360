"""Plain-PyTorch reference of BEVHeight's non-network half (docs/bevheight-io.md):
calibration -> model matrices, image preprocessing (OpenCV resize, the engine's choice), frustum,
height-based lifting, voxel ids, voxel pooling, CenterPoint decoding, circle NMS, KITTI label lines.

float32 wherever BEVHeight computes in float32 (torch.inverse / matmul on 4x4 float matrices).
The network half (reference model) imports: create_frustum, get_geometry, voxel_params, voxel_ids,
voxel_pooling, camera_mlp_input, get_bboxes."""
import math

import cv2
import numpy as np
import torch

# ----------------------------------------------------------------------------------------------
# calibration


def get_denorm(ego2sensor):
    """Plane z = 0 of the ego frame in camera coordinates (gen_info_dair / dataset get_denorm):
    returns (a, b, c, d) with (a, b, c) the up normal and d the camera height."""
    e2s = np.asarray(ego2sensor)
    pts = np.array([[0, 0, 0, 1], [0, 1, 0, 1], [1, 1, 0, 1]], dtype=e2s.dtype).T
    p = (e2s @ pts)[:3].T
    n = np.cross(p[1] - p[0], p[2] - p[0])
    d = -np.dot(n, p[0])
    return -np.array([n[0], n[1], n[2], d])


def get_sensor2virtual(denorm):
    """Rodrigues rotation (float32, cv2) mapping the down normal -denorm[:3] onto +y (BEVHeight)."""
    target = -np.array(denorm[:3], dtype=np.float64)
    target = target / np.sqrt(np.sum(target ** 2))
    origin = np.array([0.0, 1.0, 0.0])
    theta = math.acos(max(-1.0, min(1.0, float(np.inner(target, origin)))))
    axis = np.cross(target, origin)
    s = np.sqrt(np.sum(axis ** 2))
    if s < 1e-15:  # degenerate (camera looking straight along the normal): NaN upstream, identity here
        rot = np.eye(3, dtype=np.float32)
    else:
        axis = (axis / s).astype(np.float32)
        rot, _ = cv2.Rodrigues(axis * theta)
        rot = rot.astype(np.float32)
    m = np.eye(4, dtype=np.float32)
    m[:3, :3] = rot
    return m


def camera_mats(K, lidar2cam, denorm=None):
    """Model matrices of one camera, as BEVHeight's dataset builds them (float32):
    sensor2ego (camera -> ego), intrin 4x4, sensor2virtual 4x4, reference height, denorm.
    denorm None: DAIR rule (ego plane z = 0)."""
    l2c = np.asarray(lidar2cam, dtype=np.float64)
    sensor2ego = np.linalg.inv(l2c).astype(np.float32)       # info: inverse(T_l2c) in float64
    ego2sensor = torch.inverse(torch.from_numpy(sensor2ego)).numpy()  # dataset round trip (float32)
    if denorm is None:
        denorm = get_denorm(ego2sensor.astype(np.float64))
    denorm = np.asarray(denorm, dtype=np.float64)
    ref_h = np.float32(abs(denorm[3]) / np.sqrt(np.sum(denorm[:3] ** 2)))
    intrin = np.zeros((4, 4), dtype=np.float32)
    intrin[:3, :3] = np.asarray(K, dtype=np.float32)
    intrin[3, 3] = 1
    return dict(sensor2ego=torch.from_numpy(sensor2ego), intrin=torch.from_numpy(intrin),
                sensor2virtual=torch.from_numpy(get_sensor2virtual(denorm)),
                reference_height=torch.tensor(ref_h), denorm=denorm)


def rope3d_lidar2cam(denorm):
    """Ego frame synthesised from a Rope3D ground plane (gen_info_rope3d.get_cam2lidar): returns T_l2c."""
    rv = get_sensor2virtual(denorm)[:3, :3].astype(np.float64)
    rx = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])
    rz = np.array([[0.0, 1, 0], [-1, 0, 0], [0, 0, 1]])
    c2l = np.eye(4)
    c2l[:3, :3] = rz @ (rx @ rv)
    c2l[:3, 3] = [0, 0, abs(denorm[3]) / np.sqrt(np.sum(np.asarray(denorm[:3]) ** 2))]
    return np.linalg.inv(c2l)


# ----------------------------------------------------------------------------------------------
# image preprocessing

INTERP = {"cubic": cv2.INTER_CUBIC, "linear": cv2.INTER_LINEAR, "area": cv2.INTER_AREA,
          "nearest": cv2.INTER_NEAREST}


def test_time_aug(src_hw, final_hw, bot_pct_lim=(0.0, 0.0)):
    """sample_ida_augmentation at test: returns resize, resize_dims (w, h), crop (x0, y0, x1, y1), ida 4x4."""
    H, W = src_hw
    fH, fW = final_hw
    resize = max(fH / H, fW / W)
    newW, newH = int(W * resize), int(H * resize)
    crop_h = int((1 - np.mean(bot_pct_lim)) * newH) - fH
    crop_w = int(max(0, newW - fW) / 2)
    crop = (crop_w, crop_h, crop_w + fW, crop_h + fH)
    ida = torch.eye(4)
    ida[0, 0] = resize
    ida[1, 1] = resize
    ida[0, 3] = -crop[0]
    ida[1, 3] = -crop[1]
    return resize, (newW, newH), crop, ida


def preprocess_image(img_bgr, src_hw=(1080, 1920), final_hw=(864, 1536), bot_pct_lim=(0.0, 0.0),
                     mean=(123.675, 116.28, 103.53), std=(58.395, 57.12, 57.375), bgr_quirk=True,
                     interp="pil_bicubic"):
    """uint8 BGR image (cv2.imread) -> float32 [3, fH, fW]. Resize with PIL's default bicubic
    (BEVHeight's path, "pil_bicubic") or an OpenCV filter, crop with zero padding, normalisation
    as mmcv.imnormalize: cv2.subtract(x, mean), cv2.multiply(., 1 / std) in float64 scalars.
    bgr_quirk: BEVHeight's to_rgb on an RGB array -> the network sees B, G, R."""
    assert img_bgr.dtype == np.uint8 and img_bgr.ndim == 3 and img_bgr.shape[2] == 3
    assert img_bgr.shape[:2] == tuple(src_hw), f"image {img_bgr.shape[:2]} != config {src_hw}"
    _, (rw, rh), crop, _ = test_time_aug(src_hw, final_hw, bot_pct_lim)
    if interp == "pil_bicubic":
        from PIL import Image
        img = np.asarray(Image.fromarray(img_bgr[..., ::-1].copy()).resize((rw, rh)))[..., ::-1].copy()
    else:
        img = cv2.resize(img_bgr, (rw, rh), interpolation=INTERP[interp])
    return normalize_crop(img, crop, final_hw, mean, std, bgr_quirk)


def normalize_crop(img_bgr_resized, crop, final_hw, mean, std, bgr_quirk):
    fH, fW = final_hw
    out = np.zeros((fH, fW, 3), dtype=np.uint8)
    x0, y0 = crop[0], crop[1]
    rh, rw = img_bgr_resized.shape[:2]
    sx0, sy0, sx1, sy1 = max(x0, 0), max(y0, 0), min(x0 + fW, rw), min(y0 + fH, rh)
    if sx1 > sx0 and sy1 > sy0:
        out[sy0 - y0:sy1 - y0, sx0 - x0:sx1 - x0] = img_bgr_resized[sy0:sy1, sx0:sx1]
    x = out.astype(np.float32)
    if not bgr_quirk:
        x = x[..., ::-1]
    # mmcv.imnormalize_ (float32 mean/std as BEVHeight's dataset holds them): cv2.subtract and
    # cv2.multiply with float64 scalars, double arithmetic rounded to float32 after each step
    m = np.float64(np.asarray(mean, dtype=np.float32).reshape(1, -1))
    s_inv = 1 / np.float64(np.asarray(std, dtype=np.float32).reshape(1, -1))
    x = np.ascontiguousarray(x)
    cv2.subtract(x, m, x)
    cv2.multiply(x, s_inv, x)
    return torch.from_numpy(np.ascontiguousarray(x.transpose(2, 0, 1)))


def preprocess_image_pil(img_bgr, **kw):
    """BEVHeight's own path (PIL bicubic resize) for comparison only; needs Pillow."""
    from PIL import Image
    src_hw = kw.get("src_hw", (1080, 1920))
    final_hw = kw.get("final_hw", (864, 1536))
    _, (rw, rh), crop, _ = test_time_aug(src_hw, final_hw, kw.get("bot_pct_lim", (0.0, 0.0)))
    pil = Image.fromarray(img_bgr[..., ::-1].copy()).resize((rw, rh))  # default filter (BICUBIC)
    return np.asarray(pil)[..., ::-1].copy()


# ----------------------------------------------------------------------------------------------
# frustum, geometry, voxels


def create_frustum(final_hw, downsample, d_bound):
    """[D, fH, fW, 4] = (u', v', d_k, 1); d_k = dmin + (dmax - dmin) (k/D)^1.5 in float64."""
    ogfH, ogfW = final_hw
    fH, fW = ogfH // downsample, ogfW // downsample
    D = int(d_bound[2])
    d = np.power(np.arange(D) / D, 1.5)
    d = d_bound[0] + d * (d_bound[1] - d_bound[0])
    d = torch.tensor(d, dtype=torch.float).view(-1, 1, 1).expand(-1, fH, fW)
    xs = torch.linspace(0, ogfW - 1, fW, dtype=torch.float).view(1, 1, fW).expand(D, fH, fW)
    ys = torch.linspace(0, ogfH - 1, fH, dtype=torch.float).view(1, fH, 1).expand(D, fH, fW)
    return torch.stack((xs, ys, d, torch.ones_like(d)), -1)


def height2location(points, sensor2ego, sensor2virtual, intrin, reference_heights):
    """points (B, N, D, H, W, 4, 1) after ida^-1; mats (B, N, 4, 4); reference_heights (B, N)."""
    B, N = sensor2ego.shape[:2]
    ref = reference_heights.view(B, N, 1, 1, 1, 1, 1).repeat(1, 1, *points.shape[2:5], 1, 1)
    height = -1 * points[:, :, :, :, :, 2, :] + ref[:, :, :, :, :, 0, :]
    pc = points.clone()
    pc[:, :, :, :, :, 2, :] = 10
    pc = torch.cat((pc[:, :, :, :, :, :2] * pc[:, :, :, :, :, 2:3], pc[:, :, :, :, :, 2:]), 5)
    combine_virtual = sensor2virtual.matmul(torch.inverse(intrin))
    pv = combine_virtual.view(B, N, 1, 1, 1, 4, 4).matmul(pc)
    ratio = height[:, :, :, :, :, 0] / pv[:, :, :, :, :, 1, 0]
    ratio = ratio.view(B, N, *ratio.shape[2:5], 1, 1).repeat(1, 1, 1, 1, 1, 4, 1)
    pts = pv * ratio
    pts[:, :, :, :, :, 3, :] = 1
    combine_ego = sensor2ego.matmul(torch.inverse(sensor2virtual))
    return combine_ego.view(B, N, 1, 1, 1, 4, 4).matmul(pts)


def get_geometry(frustum, sensor2ego, sensor2virtual, intrin, ida, reference_heights, bda):
    """Ego xyz of every frustum point: (B, N, D, H, W, 3). mats (B, N, 4, 4), bda (B, 4, 4)."""
    B, N = sensor2ego.shape[:2]
    pts = ida.view(B, N, 1, 1, 1, 4, 4).inverse().matmul(frustum.unsqueeze(-1))
    pts = height2location(pts, sensor2ego, sensor2virtual, intrin, reference_heights)
    bda = bda.unsqueeze(1).repeat(1, N, 1, 1).view(B, N, 1, 1, 1, 4, 4)
    pts = (bda @ pts).squeeze(-1)
    return pts[..., :3]


def camera_mlp_input(sensor2ego, intrin, ida, bda):
    """HeightNet's 27-D camera vector: (B, N, 27). mats (B, N, 4, 4), bda (B, 4, 4)."""
    B, N = sensor2ego.shape[:2]
    bda = bda.view(B, 1, 4, 4).repeat(1, N, 1, 1)
    v = torch.stack([intrin[:, :, 0, 0], intrin[:, :, 1, 1], intrin[:, :, 0, 2], intrin[:, :, 1, 2],
                     ida[:, :, 0, 0], ida[:, :, 0, 1], ida[:, :, 0, 3], ida[:, :, 1, 0], ida[:, :, 1, 1],
                     ida[:, :, 1, 3], bda[:, :, 0, 0], bda[:, :, 0, 1], bda[:, :, 1, 0], bda[:, :, 1, 1],
                     bda[:, :, 2, 2]], dim=-1)
    return torch.cat([v, sensor2ego[:, :, :3, :].reshape(B, N, -1)], -1)


def voxel_params(x_bound, y_bound, z_bound):
    """The LSSFPN buffers voxel_size, voxel_coord (float32) and voxel_num (int64)."""
    rows = [x_bound, y_bound, z_bound]
    size = torch.Tensor([r[2] for r in rows])
    coord = torch.Tensor([r[0] + r[2] / 2.0 for r in rows])
    num = torch.LongTensor([int((r[1] - r[0]) / r[2]) for r in rows])
    return size, coord, num


def voxel_ids(geom, voxel_size, voxel_coord):
    """int32 ids ((xyz - (coord - size/2)) / size).int() (truncation toward zero), float32.
    Non-finite coordinates map to -1 (the engine drops them; CUDA would give 0 or saturate)."""
    t = (geom - (voxel_coord - voxel_size / 2.0)) / voxel_size
    bad = ~torch.isfinite(t) | (t.abs() >= 2.0 ** 31 - 128)
    t = torch.where(bad, torch.full_like(t, -1.0), t)
    return t.int()


def voxel_pooling(geom_ids, feats, voxel_num):
    """Sum pooling (ops/voxel_pooling, CPU): geom_ids (B, N, D, H, W, 3) int, feats
    (B, N, D, H, W, C) -> (B, C, Y, X). Points outside [0, num) on any axis are skipped."""
    B = feats.shape[0]
    C = feats.shape[-1]
    X, Y, Z = [int(v) for v in voxel_num]
    ids = geom_ids.reshape(B, -1, 3).long()
    f = feats.reshape(B, -1, C)
    out = torch.zeros(B, Y * X, C, dtype=feats.dtype)
    for b in range(B):
        i = ids[b]
        keep = (i[:, 0] >= 0) & (i[:, 0] < X) & (i[:, 1] >= 0) & (i[:, 1] < Y) & (i[:, 2] >= 0) & (i[:, 2] < Z)
        cell = i[keep, 1] * X + i[keep, 0]
        out[b].index_add_(0, cell, f[b][keep])
    return out.view(B, Y, X, C).permute(0, 3, 1, 2).contiguous()


def lift_and_pool(prob, context, geom_ids, voxel_num):
    """prob (B, D, H, W), context (B, C, H, W), geom_ids (B, 1, D, H, W, 3) -> BEV (B, C, Y, X),
    materialising the outer product exactly like BEVHeight (N = 1 camera)."""
    feat = prob.unsqueeze(1) * context.unsqueeze(2)                  # (B, C, D, H, W)
    feat = feat.unsqueeze(1).permute(0, 1, 3, 4, 5, 2).contiguous()  # (B, 1, D, H, W, C)
    return voxel_pooling(geom_ids, feat, voxel_num)


# ----------------------------------------------------------------------------------------------
# decoding + NMS (mmdet3d v0.18.1 CenterPointBBoxCoder / CenterHead.get_bboxes, circle NMS)

DEFAULT_DECODE = dict(pc_range_xy=[0.0, -51.2], voxel_size=[0.1, 0.1], out_size_factor=4, max_num=500,
                      score_threshold=0.1, post_center_range=[0.0, -61.2, -10.0, 122.4, 61.2, 10.0],
                      min_radius=[4, 12, 10, 1, 0.85, 0.175], post_max_size=83, task_classes=[1, 2, 2, 1, 2, 2],
                      norm_bbox=True)


def _topk(scores, K):
    B, cat, H, W = scores.shape
    ts, ti = torch.topk(scores.view(B, cat, -1), K)
    ti = ti % (H * W)
    ys = (ti.float() / torch.tensor(W, dtype=torch.float)).int().float()
    xs = (ti % W).int().float()
    s, ind = torch.topk(ts.view(B, -1), K)
    cls = (ind / torch.tensor(K, dtype=torch.float)).int()
    g = lambda t: t.view(B, -1, 1).gather(1, ind.unsqueeze(2)).view(B, K)  # noqa: E731
    return s, g(ti), cls, g(ys), g(xs)


def _gather(feat, inds):
    B, C = feat.shape[:2]
    f = feat.permute(0, 2, 3, 1).reshape(B, -1, C)
    return f.gather(1, inds.unsqueeze(2).expand(-1, -1, C))


def decode_task(pred, cfg):
    """pred: dict reg, height, dim, rot, vel (optional), heatmap (logits), each (B, k, H, W).
    Returns per sample dict(bboxes (M, 9) [x y z_center dx dy dz yaw vx vy], scores, labels)."""
    heat = pred["heatmap"].sigmoid()
    B, cat, H, W = heat.shape
    K = min(cfg["max_num"], H * W)
    scores, inds, clses, ys, xs = _topk(heat, K)
    reg = _gather(pred["reg"], inds)
    xs = xs.view(B, K, 1) + reg[:, :, 0:1]
    ys = ys.view(B, K, 1) + reg[:, :, 1:2]
    rot = _gather(pred["rot"], inds)
    yaw = torch.atan2(rot[:, :, 0:1], rot[:, :, 1:2])
    hei = _gather(pred["height"], inds)
    dim = pred["dim"].exp() if cfg["norm_bbox"] else pred["dim"]
    dim = _gather(dim, inds)
    xs = xs * cfg["out_size_factor"] * cfg["voxel_size"][0] + cfg["pc_range_xy"][0]
    ys = ys * cfg["out_size_factor"] * cfg["voxel_size"][1] + cfg["pc_range_xy"][1]
    parts = [xs, ys, hei, dim, yaw]
    if pred.get("vel") is not None:
        parts.append(_gather(pred["vel"], inds))
    else:
        parts.append(torch.zeros(B, K, 2))
    boxes = torch.cat(parts, dim=2)
    pcr = torch.tensor(cfg["post_center_range"], dtype=torch.float)
    mask = (boxes[..., :3] >= pcr[:3]).all(2) & (boxes[..., :3] <= pcr[3:]).all(2)
    mask &= scores > cfg["score_threshold"]
    return [dict(bboxes=boxes[i, mask[i]], scores=scores[i, mask[i]], labels=clses[i, mask[i]])
            for i in range(B)]


def circle_nms(dets, thresh, post_max_size=83):
    """dets (n, 3) float32 numpy [x, y, score]; greedy on squared centre distance <= thresh."""
    x1, y1, scores = dets[:, 0], dets[:, 1], dets[:, 2]
    order = scores.argsort()[::-1].astype(np.int32)
    n = dets.shape[0]
    sup = np.zeros(n, dtype=np.int32)
    keep = []
    for _i in range(n):
        i = order[_i]
        if sup[i] == 1:
            continue
        keep.append(i)
        for _j in range(_i + 1, n):
            j = order[_j]
            if sup[j] == 1:
                continue
            dist = (x1[i] - x1[j]) ** 2 + (y1[i] - y1[j]) ** 2
            if float(dist) <= thresh:  # numba: float32 distance vs float64 threshold
                sup[j] = 1
    return keep[:post_max_size]


def get_bboxes(preds, cfg=None):
    """preds: list over tasks of dicts (decode_task inputs). Returns per sample
    (boxes (M, 9) with z = BOTTOM, scores (M), labels (M) int32 global)."""
    cfg = dict(DEFAULT_DECODE, **(cfg or {}))
    rets = []
    for t, pred in enumerate(preds):
        out = []
        for r in decode_task(pred, cfg):
            dets = torch.cat([r["bboxes"][:, :2], r["scores"].view(-1, 1)], 1).numpy()
            keep = torch.tensor(circle_nms(dets, cfg["min_radius"][t], cfg["post_max_size"]), dtype=torch.long)
            out.append(dict(bboxes=r["bboxes"][keep], scores=r["scores"][keep], labels=r["labels"][keep]))
        rets.append(out)
    res = []
    for i in range(len(rets[0])):
        boxes = torch.cat([rt[i]["bboxes"] for rt in rets])
        boxes[:, 2] = boxes[:, 2] - boxes[:, 5] * 0.5
        scores = torch.cat([rt[i]["scores"] for rt in rets])
        off = np.cumsum([0] + list(cfg["task_classes"]))
        labels = torch.cat([(rt[i]["labels"] + int(off[t])).int() for t, rt in enumerate(rets)])
        res.append((boxes, scores, labels))
    return res


# ----------------------------------------------------------------------------------------------
# KITTI label lines (evaluators/result2kitti.py)

CLASSES = ["car", "truck", "construction_vehicle", "bus", "trailer", "barrier", "motorcycle", "bicycle",
           "pedestrian", "traffic_cone"]
DAIR_MAP = {"car": "Car", "van": "Car", "truck": "Car", "bus": "Car", "pedestrian": "Pedestrian",
            "bicycle": "Cyclist", "trailer": "Cyclist", "motorcycle": "Cyclist"}


def _normalize_angle(a):
    r = np.arctan(np.tan(a))
    if np.cos(a) < 0:
        r = r + math.pi
    return r


def box_corners(l, w, h, yaw, bottom):
    """8 corners (3, 8) of a box with length l along yaw, width w, from z_bottom up (result2kitti)."""
    R = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]])
    c = np.array([[l / 2, l / 2, -l / 2, -l / 2, l / 2, l / 2, -l / 2, -l / 2],
                  [w / 2, -w / 2, -w / 2, w / 2, w / 2, -w / 2, -w / 2, w / 2],
                  [0, 0, 0, 0, h, h, h, h]])
    return R @ c + np.asarray(bottom, dtype=np.float64).reshape(3, 1)


def box_image_rect(b, P, T, img_wh):
    """Image rectangle (x1, y1, x2, y2) of a decoded box b (x y z_bottom dx dy dz yaw ..., float64):
    its 8 corners (length b[4] along yaw, as result2kitti's get_lidar_3d_8points) projected with
    P = [K|0] and T = T_l2c, min/max, clipped to [0, W] x [0, H]. Corners behind the camera are
    not handled (as the reference)."""
    corners = box_corners(b[4], b[3], b[5], b[6], [b[0], b[1], b[2]])
    ext = np.concatenate([corners, np.ones((1, 8))], 0)
    p2 = P @ (T @ ext)
    u, v = p2[0] / p2[2], p2[1] / p2[2]
    x1, y1 = max(u.min(), 0.0), max(v.min(), 0.0)
    x2, y2 = min(u.max(), img_wh[0]), min(v.max(), img_wh[1])
    return x1, y1, x2, y2


def kitti_lines(boxes, scores, labels, K, lidar2cam, img_wh=(1920, 1080), score_thr=0.45,
                class_names=CLASSES, class_map=DAIR_MAP):
    """boxes (M, 9) with z = bottom (ego). Returns the label file lines (no newline)."""
    T = np.asarray(lidar2cam, dtype=np.float64)
    R, t = T[:3, :3], T[:3, 3:4]
    P = np.concatenate([np.asarray(K, dtype=np.float64), np.zeros((3, 1))], 1)
    lines = []
    for b, s, lab in zip(np.asarray(boxes, dtype=np.float64), np.asarray(scores), np.asarray(labels)):
        name = class_names[int(lab)]
        s = float(s)
        if not (s > score_thr and name in class_map):
            continue
        x, y, z = b[0], b[1], b[2]
        w, l, h = b[4], b[3], b[5]  # _format_bbox wlh = box[[4, 3, 5]]; result2kitti w, l, h = size
        yaw = b[6]
        bc = R @ np.array([[x], [y], [z]]) + t
        cam = box_corners(l, w, h, yaw, [x, y, z])  # obj_size [l, w, h]: only the heading matters
        cc = R @ cam + t
        dx, dz = cc[0, 0] - cc[0, 3], cc[2, 0] - cc[2, 3]
        yaw_cam = math.atan2(-dz, dx)
        alpha = yaw_cam - math.atan2(bc[0, 0], bc[2, 0])
        if alpha > math.pi:
            alpha -= 2.0 * math.pi
        if alpha <= -math.pi:
            alpha += 2.0 * math.pi
        alpha = _normalize_angle(alpha)
        ry = 0.5 * np.pi - yaw
        x1, y1, x2, y2 = box_image_rect(b, P, T, img_wh)
        vals = [alpha, x1, y1, x2, y2, h, l, w, bc[0, 0], bc[1, 0], bc[2, 0], ry, s]
        # columns 8-10 are written h, l(var), w(var) = dz, box[3], box[4]
        lines.append(" ".join([class_map[name], "0", "0"] + [str(round(float(v_), 4)) for v_ in vals]))
    return lines
