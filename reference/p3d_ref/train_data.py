"""Training data for reference/train.py: a DAIR-V2X-I-layout folder (what `pro3d synth` writes,
docs/eval-formats) -> network inputs and 3D targets (training.md §1.1, §3, §6).

Layout read: data_info.json (image_path, calib_*_path, label_camera_std_path, camera_id, night),
single-infrastructure-split-data.json ({"train": [ids], "val": [ids]}), image/NNNNNN.jpg,
calib/camera_intrinsic (cam_K), calib/virtuallidar_to_camera (rotation, translation),
label/camera (3d_location = gravity centre in the virtual-LiDAR frame, 3d_dimensions l w h,
rotation, 2d_box, type).

Every problem with the input raises DataError(one line naming the file); train.py prints it and
exits 2. Per-sample randomness (augmentation, prompt jitter) comes from a numpy Generator seeded
by (seed, epoch, sample index), so a sample is the same whatever the worker, rank or resume point."""
import json
import math
import os

import cv2
import numpy as np
import torch

from p3d_ref import bev_geom

DAIR_TYPES = ["car", "truck", "van", "bus", "pedestrian", "cyclist", "tricyclist", "motorcyclist", "barrowlist"]
# BEVHeight's training map DAIR type -> nuScenes class (bevheight.md §9.3)
BEV_CLASS_MAP = {"car": "car", "van": "car", "truck": "truck", "bus": "bus", "pedestrian": "pedestrian",
                 "cyclist": "bicycle", "tricyclist": "bicycle", "motorcyclist": "bicycle", "barrowlist": "bicycle"}
SPLIT_FILE = "single-infrastructure-split-data.json"


class DataError(Exception):
    """Bad training input: str(e) is the one line to print."""


DEFAULT_CACHE_MB = 2048


class FrameCache:
    """Decoded frames (and preprocessed inputs) kept in memory up to a byte budget; once it is
    full, new entries are not kept and are decoded again when next read. Decoding and
    preprocessing are deterministic, so a sample is the same bit for bit whether it came from the
    cache or from the file: the budget changes speed and memory, never the training run. A full
    DAIR-V2X-I split decoded (7058 frames of 1920x1080) would take ~44 GB."""

    def __init__(self, max_mb=DEFAULT_CACHE_MB):
        self.max_bytes, self.used, self.d = int(max_mb) << 20, 0, {}

    @staticmethod
    def _nbytes(v):
        if isinstance(v, (tuple, list)):
            return sum(FrameCache._nbytes(x) for x in v)
        if isinstance(v, torch.Tensor):
            return v.element_size() * v.nelement()
        return getattr(v, "nbytes", 0)

    def get(self, key):
        return self.d.get(key)

    def __contains__(self, key):
        return key in self.d

    def __getitem__(self, key):
        return self.d[key]

    def __setitem__(self, key, v):
        n = self._nbytes(v)
        if key not in self.d and self.used + n <= self.max_bytes:
            self.d[key] = v
            self.used += n


def _read_json(path, what):
    try:
        with open(path) as f:
            return json.load(f)
    except FileNotFoundError:
        raise DataError(f"{path}: {what} not found") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DataError(f"{path}: {what} is not valid JSON ({e})") from None


def _num(v, path, key):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise DataError(f"{path}: '{key}' must be a finite number, got {v!r}")
    return float(v)


def read_calib(root, info):
    """-> K (3x3 float64), lidar2cam T_l2c (4x4 float64), (W, H) from the intrinsic file."""
    ip = os.path.join(root, info["calib_camera_intrinsic_path"])
    js = _read_json(ip, "camera intrinsic")
    k = js.get("cam_K") if isinstance(js, dict) else None
    if not isinstance(k, list) or len(k) != 9:
        raise DataError(f"{ip}: 'cam_K' must be a list of 9 numbers")
    K = np.array([_num(v, ip, "cam_K") for v in k]).reshape(3, 3)
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise DataError(f"{ip}: focal lengths must be positive")
    lp = os.path.join(root, info["calib_virtuallidar_to_camera_path"])
    js = _read_json(lp, "virtual-LiDAR-to-camera calibration")
    try:
        R = np.array(js["rotation"], dtype=np.float64).reshape(3, 3)
        t = np.array(js["translation"], dtype=np.float64).reshape(3)
    except (KeyError, TypeError, ValueError):
        raise DataError(f"{lp}: needs 'rotation' (3x3) and 'translation' (3) numbers") from None
    if not (np.isfinite(R).all() and np.isfinite(t).all()) or abs(np.linalg.det(R) - 1) > 1e-3:
        raise DataError(f"{lp}: 'rotation' is not a finite rotation matrix")
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return K, T


def read_labels(path):
    """-> list of dicts type (lowercase DAIR), box9 [x y z dx dy dz yaw 0 0] (gravity centre,
    dx = w, dy = l, training.md §1.1), box2d (x0 y0 x1 y1)."""
    js = _read_json(path, "label file")
    if not isinstance(js, list):
        raise DataError(f"{path}: label file must be a JSON array of objects")
    out = []
    for i, o in enumerate(js):
        try:
            typ = str(o["type"]).lower()
            loc, dim, b2 = o["3d_location"], o["3d_dimensions"], o["2d_box"]
            x, y, z = (_num(loc[k], path, f"object {i} 3d_location.{k}") for k in "xyz")
            l, w, h = (_num(dim[k], path, f"object {i} 3d_dimensions.{k}") for k in "lwh")
            yaw = _num(o["rotation"], path, f"object {i} rotation")
            box2d = [_num(b2[k], path, f"object {i} 2d_box.{k}") for k in ("xmin", "ymin", "xmax", "ymax")]
        except (KeyError, TypeError):
            raise DataError(f"{path}: object {i} lacks type / 3d_location / 3d_dimensions / rotation / 2d_box") from None
        yaw = math.atan2(math.sin(yaw), math.cos(yaw))
        out.append(dict(type=typ, box9=[x, y, z, w, l, h, yaw, 0.0, 0.0], box2d=box2d))
    return out


def read_dataset(root, split):
    """-> list of frame dicts (id, image, K, T, camera, night, objects) of the split."""
    if not os.path.isdir(root):
        raise DataError(f"{root}: dataset folder not found")
    infos = _read_json(os.path.join(root, "data_info.json"), "data_info.json")
    sp = os.path.join(root, SPLIT_FILE)
    splits = _read_json(sp, "split file")
    if not isinstance(splits, dict) or split not in splits or not isinstance(splits[split], list):
        raise DataError(f"{sp}: no '{split}' list")
    if not splits[split]:
        raise DataError(f"{sp}: split '{split}' is empty")
    by_id = {}
    for info in infos if isinstance(infos, list) else []:
        if isinstance(info, dict) and isinstance(info.get("image_path"), str):
            by_id[os.path.splitext(os.path.basename(info["image_path"]))[0]] = info
    frames = []
    for fid in splits[split]:
        info = by_id.get(str(fid))
        if info is None:
            raise DataError(f"{os.path.join(root, 'data_info.json')}: frame '{fid}' of split '{split}' is not listed")
        for k in ("calib_camera_intrinsic_path", "calib_virtuallidar_to_camera_path"):
            if not isinstance(info.get(k), str):
                raise DataError(f"{os.path.join(root, 'data_info.json')}: frame '{fid}' has no '{k}'")
        img = os.path.join(root, info["image_path"])
        if not os.path.isfile(img):
            raise DataError(f"{img}: image missing (frame '{fid}')")
        K, T = read_calib(root, info)
        objs = read_labels(os.path.join(root, info.get("label_camera_std_path", f"label/camera/{fid}.json")))
        frames.append(dict(id=str(fid), image=img, K=K, T=T, camera=int(info.get("camera_id", 0)),
                           night=bool(info.get("night", False)), objects=objs))
    return frames


def class_index(frames, class_map, head_names, where):
    """Per object: its head label (index in head_names) through class_map (DAIR type -> head
    name); an unknown type stops with one line."""
    for f in frames:
        for o in f["objects"]:
            if o["type"] not in class_map:
                raise DataError(f"{where}/label/camera/{f['id']}.json: class '{o['type']}' is not in the class map "
                                f"{sorted(class_map)}")
            o["label"] = head_names.index(class_map[o["type"]])


def read_image(path):
    img = cv2.imread(path, cv2.IMREAD_COLOR)
    if img is None:
        raise DataError(f"{path}: cannot decode the image")
    return img


def read_prompt_file(path, classes):
    """Predicted 2D boxes (docs/pro3d.md 'Prompts' JSON) -> list of (box, class index, score)."""
    js = _read_json(path, "prompts file")
    dets = js.get("detections") if isinstance(js, dict) else js
    if not isinstance(dets, list):
        raise DataError(f"{path}: expected {{\"detections\": [...]}} or an array")
    out = []
    for i, d in enumerate(dets):
        try:
            box = [_num(v, path, f"prompt {i} box") for v in d["box"]]
            if "class_name" in d:
                c = classes.index(str(d["class_name"]).lower())
            else:
                c = int(d["class_id"])
            s = _num(d.get("score", 1.0), path, f"prompt {i} score")
        except (KeyError, TypeError, ValueError):
            raise DataError(f"{path}: prompt {i} needs 'box' [4] and a known 'class_name' / 'class_id'") from None
        if len(box) != 4 or box[2] <= box[0] or box[3] <= box[1] or not 0 <= c < len(classes):
            raise DataError(f"{path}: prompt {i} has a bad box or class")
        out.append((box, c, s))
    return out


# ---------------------------------------------------------------------------------------------
# augmentation (training.md §3.1 item 1: virtual camera, p = 0.5)

def recam_params(rng):
    if rng.random() >= 0.5:
        return None
    return (float(rng.normal(1.0, 0.20)), float(rng.normal(0.0, 2.00)), float(rng.normal(0.0, 0.67)))


def recam(img_bgr, K, T, params):
    """Virtual camera: returns (image, K', T') with K' = ratio K[:2,:2], E' = Rx(pitch) Rz(roll) E;
    the image is scaled about the principal point, rotated by -roll about it and shifted by
    t_pitch (PIL, as upstream); GT boxes are unchanged."""
    from PIL import Image
    ratio, roll, pitch = params
    H, W = img_bgr.shape[:2]
    K2 = K.copy()
    K2[:2, :2] *= ratio
    r, p = math.radians(roll), math.radians(pitch)
    Rz = np.array([[math.cos(r), -math.sin(r), 0], [math.sin(r), math.cos(r), 0], [0, 0, 1]])
    Rx = np.array([[1, 0, 0], [0, math.cos(p), -math.sin(p)], [0, math.sin(p), math.cos(p)]])
    R4 = np.eye(4)
    R4[:3, :3] = Rx @ Rz
    T2 = R4 @ T
    cx, cy = K[0, 2], K[1, 2]
    h = K2 @ Rx @ np.linalg.inv(K2) @ np.array([cx, cy, 1.0])
    t_pitch = int(h[1] - cy)
    pil = Image.fromarray(img_bgr[..., ::-1].copy())
    pil = pil.resize((int(W * ratio), int(H * ratio)), Image.LANCZOS)
    if ratio <= 1:
        canvas = Image.new("RGB", (W, H))
        canvas.paste(pil, (int(cx * (1 - ratio)), int(cy * (1 - ratio))))
        pil = canvas
    else:
        x0, y0 = int(cx * (ratio - 1)), int(cy * (ratio - 1))
        pil = pil.crop((x0, y0, x0 + W, y0 + H))
    pil = pil.rotate(-roll, resample=Image.BICUBIC, center=(int(cx), int(cy)), translate=(0, t_pitch))
    return np.asarray(pil)[..., ::-1].copy(), K2, T2, (ratio, roll, t_pitch, cx, cy)


def warp_boxes(boxes, warp, wh):
    """The recam image warp applied to xyxy boxes (training.md §3.3): corners scaled about the
    principal point, rotated by -roll about (int cx, int cy), shifted by t_pitch; hull, clipped."""
    if warp is None or len(boxes) == 0:
        return boxes
    ratio, roll, tp, cx, cy = warp
    out = []
    a = math.radians(roll)  # PIL rotate(-roll) turns the picture clockwise by -roll... as seen on screen
    ca, sa = math.cos(a), math.sin(a)
    for b in boxes:
        pts = []
        for x, y in ((b[0], b[1]), (b[2], b[1]), (b[0], b[3]), (b[2], b[3])):
            x, y = cx + (x - cx) * ratio, cy + (y - cy) * ratio
            dx, dy = x - int(cx), y - int(cy)
            pts.append((int(cx) + ca * dx - sa * dy, int(cy) + sa * dx + ca * dy + tp))
        xs, ys = [q[0] for q in pts], [q[1] for q in pts]
        out.append([min(max(min(xs), 0), wh[0]), min(max(min(ys), 0), wh[1]),
                    min(max(max(xs), 0), wh[0]), min(max(max(ys), 0), wh[1])])
    return out


def jitter_boxes(boxes, rng, lam, wh):
    """DN-like GT prompt jitter (training.md §6.2 [D]): each corner += U(-lam, lam) (w/2, h/2),
    clipped to the image; a box that collapses keeps its original."""
    out = []
    for b in boxes:
        w2, h2 = (b[2] - b[0]) / 2, (b[3] - b[1]) / 2
        u = rng.uniform(-lam, lam, 4)
        j = [b[0] + u[0] * w2, b[1] + u[1] * h2, b[2] + u[2] * w2, b[3] + u[3] * h2]
        j = [min(max(j[0], 0), wh[0]), min(max(j[1], 0), wh[1]), min(max(j[2], 0), wh[0]), min(max(j[3], 0), wh[1])]
        out.append(j if j[2] > j[0] and j[3] > j[1] else list(b))
    return out


# ---------------------------------------------------------------------------------------------
# samples

def pair_predictions(gt_boxes, preds, min_iou=0.5):
    """Hungarian on 1 - IoU (training.md §6.2 [D]): per GT index the matched prediction's box
    (IoU >= min_iou) or None."""
    from scipy.optimize import linear_sum_assignment
    from p3d_ref.pro3d_model import iou_2d
    out = [None] * len(gt_boxes)
    if not gt_boxes or not preds:
        return out
    cost = np.array([[1.0 - iou_2d(g, p[0]) for p in preds] for g in gt_boxes])
    for r, c in zip(*linear_sum_assignment(cost)):
        if 1.0 - cost[r, c] >= min_iou:
            out[r] = preds[c][0]
    return out


class TrainSet:
    """Samples of one split. kind 'bev' (BEVHeight: one frame) or 'pro3d'; Pro3D mode 'joint'
    (one frame with a prompt per GT object) or 'per_prompt' (one (frame, object) pair: one prompt,
    one target). opts: aug (bool), jitter (lambda, 0 = exact GT prompts), prior (path template
    with {camera} and {tod} = day|night, or None), prompts_dir (predicted prompts NNNNNN.json,
    score >= score_thr, or None), seed."""

    def __init__(self, root, split, cfg, kind, class_map, head_names, opts):
        self.root, self.cfg, self.kind, self.opts = root, cfg, kind, opts
        self.frames = read_dataset(root, split)
        class_index(self.frames, class_map, head_names, root)
        self.final_hw = (cfg["final_h"], cfg["final_w"])
        self.cache = FrameCache(opts.get("cache_mb", DEFAULT_CACHE_MB))
        self.src_hw = None
        for f in self.frames:
            hw = read_image(f["image"]).shape[:2] if self.src_hw is None else self.src_hw
            self.src_hw = hw
        xb, yb = cfg["x_bound"], cfg["y_bound"]
        self.items = []
        for fi, f in enumerate(self.frames):
            inside = [oi for oi, o in enumerate(f["objects"])
                      if xb[0] <= o["box9"][0] < xb[1] and yb[0] <= o["box9"][1] < yb[1]]
            f["inside"] = inside
            if kind == "pro3d" and cfg["fusion_mode"] == "per_prompt":
                self.items += [(fi, oi) for oi in inside]
            elif kind == "bev" or inside:
                self.items.append((fi, None))
        if not self.items:
            raise DataError(f"{root}: split '{split}' has no frame with an object inside the BEV grid")
        if cfg.get("use_prior", False) and not opts.get("prior"):
            raise DataError("--prior: the model uses a scene prior (use_prior); give the prior PNG path template")

    def __len__(self):
        return len(self.items)

    def _image(self, path, what):
        img = self.cache.get(path)
        if img is None:
            if not os.path.isfile(path):
                raise DataError(f"{path}: {what} not found")
            img = read_image(path)
            if img.shape[:2] != tuple(self.src_hw):
                raise DataError(f"{path}: {what} is {img.shape[1]}x{img.shape[0]}, the frames are "
                                f"{self.src_hw[1]}x{self.src_hw[0]}")
            self.cache[path] = img
        return img

    def prior_path(self, f):
        try:
            return self.opts["prior"].format(camera=f["camera"], tod="night" if f["night"] else "day")
        except (KeyError, IndexError, ValueError) as e:
            raise DataError(f"--prior '{self.opts['prior']}': bad template ({type(e).__name__}: {e}); "
                            "use {camera} and {tod}") from None

    def _prompts(self, f, objs, rng, wh):
        """Prompt boxes (original pixels) and prompt classes for the GT objects objs."""
        classes = self.cfg["prompt_classes"]
        gt2d = [f["objects"][oi]["box2d"] for oi in objs]
        boxes = None
        if self.opts.get("prompts_dir"):
            p = os.path.join(self.opts["prompts_dir"], f["id"] + ".json")
            preds = [d for d in read_prompt_file(p, classes) if d[2] >= self.opts.get("score_thr", 0.3)]
            boxes = pair_predictions(gt2d, preds)
        jit = jitter_boxes(gt2d, rng, self.opts.get("jitter", 0.0), wh) if self.opts.get("jitter", 0.0) > 0 else gt2d
        boxes = [b if b is not None else j for b, j in zip(boxes or [None] * len(gt2d), jit)]
        cls = []
        for oi in objs:
            t = f["objects"][oi]["type"]
            if t not in classes:
                raise DataError(f"{self.root}/label/camera/{f['id']}.json: class '{t}' is not a prompt class {classes}")
            cls.append(classes.index(t))
        return boxes, cls

    def sample(self, i, epoch):
        fi, oi = self.items[i]
        f = self.frames[fi]
        rng = np.random.default_rng([self.opts.get("seed", 0), epoch, i])
        img, K, T = self._image(f["image"], "image"), f["K"], f["T"]
        params = recam_params(rng) if self.opts.get("aug") else None
        warp = None
        prior = None
        if self.cfg.get("use_prior", False):  # BEVHeight w/ scene prior or Pro3D
            prior = self._image(self.prior_path(f), "scene prior")
        if params is not None:
            img, K2, T2, warp = recam(img, K, T, params)
            if prior is not None:
                prior = recam(prior, K, T, params)[0]
            K, T = K2, T2
        key = (f["image"], "net")
        x = self.cache.get(key) if params is None else None
        if x is None:
            x = bev_geom.preprocess_image(img, tuple(self.src_hw), self.final_hw, interp="pil_bicubic")
            if prior is not None:
                x = torch.cat([x, bev_geom.preprocess_image(prior, tuple(self.src_hw), self.final_hw,
                                                            interp="pil_bicubic")])
            if params is None:
                self.cache[key] = x
        cm = bev_geom.camera_mats(K, T)
        ida = bev_geom.test_time_aug(tuple(self.src_hw), self.final_hw)[3]
        objs = f["inside"] if oi is None else [oi]
        s = dict(img=x, sensor2ego=cm["sensor2ego"], intrin=cm["intrin"], ida=ida,
                 sensor2virtual=cm["sensor2virtual"], ref_h=cm["reference_height"],
                 gt_boxes=torch.tensor([f["objects"][o]["box9"] for o in objs], dtype=torch.float32).reshape(-1, 9),
                 gt_labels=torch.tensor([f["objects"][o]["label"] for o in objs], dtype=torch.long), frame=fi)
        if self.kind == "pro3d":
            wh = (self.src_hw[1], self.src_hw[0])
            boxes, cls = self._prompts(f, objs, rng, wh)
            boxes = warp_boxes(boxes, warp, wh)
            from p3d_ref.pro3d_model import prompts_to_network
            pb = torch.tensor(boxes, dtype=torch.float32).reshape(-1, 4)
            s["prompts"] = prompts_to_network(pb, ida)
            s["prompt_classes"] = torch.tensor(cls, dtype=torch.float32)
        return s


def collate(samples):
    """-> img [B, C, H, W], BEVHeight's mats dict (B, 1, 1, 4, 4), lists gt_boxes / gt_labels (and
    prompts / prompt_classes for Pro3D)."""
    def m(k):
        return torch.stack([s[k] for s in samples]).reshape(len(samples), 1, 1, 4, 4)
    b = len(samples)
    out = dict(img=torch.stack([s["img"] for s in samples]),
               mats={"sensor2ego_mats": m("sensor2ego"), "intrin_mats": m("intrin"), "ida_mats": m("ida"),
                     "sensor2virtual_mats": m("sensor2virtual"),
                     "reference_heights": torch.stack([s["ref_h"] for s in samples]).reshape(b, 1, 1),
                     "bda_mat": torch.eye(4).reshape(1, 4, 4).repeat(b, 1, 1)},
               gt_boxes=[s["gt_boxes"] for s in samples], gt_labels=[s["gt_labels"] for s in samples],
               frames=[s["frame"] for s in samples])
    if "prompts" in samples[0]:
        out["prompts"] = [s["prompts"] for s in samples]
        out["prompt_classes"] = [s["prompt_classes"] for s in samples]
    return out
