"""Golden graphs of the BEVHeight network half (C++ runners: pro3d/tools/golden/golden_bev.cpp).

  bev_dcn      DCNv1 (mmcv DeformConv2dPack: conv_offset + deformable 3x3, groups) alone
  bev_network  the whole BEVHeight graph at a small config: every stage is an output
               (C2..C5, image neck, height logits + context, height softmax, pooled BEV, trunk
               stages, BEV neck, shared conv, every task branch, decoded boxes per sample as sets)
  bev_network_prior  the same with use_prior: a 6-channel stem over the frame (in/img) and its
               scene prior (in/prior, [B, 3, H, W] each)

The network's config keys are BevHeightConfig's (pro3d/models/bev/model.h) plus camera keys; the image
size comes from the input shape (B,3,H,W). The lifting uses the reference geometry, fed to the
engine as in/geom_xyz so the network and geometry halves are checked separately."""
import math

import numpy as np
import torch

from p3d_ref import bev_geom
from p3d_ref import bev_model as bm
from p3d_ref.graphs import Graph


def _seeded(seed):
    return torch.Generator().manual_seed(seed)


# ---------------------------------------------------------------------------------------------

def run_dcn(cfg, shape, seed):
    n, c, h, w = shape
    g = _seeded(seed)
    m = bm.DCN(c, cfg["groups"])
    m.weight.data.copy_(torch.randn(m.weight.shape, generator=g) * math.sqrt(2.0 / m.weight[0].numel()))
    m.conv_offset.weight.data.copy_(torch.randn(m.conv_offset.weight.shape, generator=g) * cfg["off_scale"] /
                                    math.sqrt(m.conv_offset.weight[0].numel()))
    m.conv_offset.bias.data.copy_(torch.randn(18, generator=g) * cfg["off_scale"])
    x = torch.randn(n, c, h, w, generator=g)
    off = m.conv_offset(x)
    y = m(x)
    weights = {"dcn." + k: v for k, v in m.state_dict().items()}
    return weights, {"x": x}, {"offset": off, "y": y}


# ---------------------------------------------------------------------------------------------

SMALL = {
    "img_depth": 50, "img_base_width": 4, "img_neck_out": 8,
    "x_bound": [0.0, 51.2, 3.2], "y_bound": [-25.6, 25.6, 3.2], "z_bound": [-5.0, 3.0, 8.0],
    "d_bound": [-2.0, 0.0, 12],
    "height_mid": 16, "context_channels": 8, "dcn_groups": 4,
    "bev_base": 8, "bev_neck_out": 8, "share_conv": 8, "head_conv": 8,
    "tasks": [["car"], ["truck", "construction_vehicle"]], "min_radius": [4, 12],
    "coder_voxel_size": [0.8, 0.8], "pc_range_xy": [0.0, -25.6],
    "post_center_range": [0.0, -35.6, -10.0, 61.2, 35.6, 10.0],
    "max_num": 60, "score_threshold": 0.1, "post_max_size": 20,
    # camera (not model keys): height above the ego z=0 plane, pitch down, focal of the
    # original image, original image scale relative to the network input (ida = 1/scale)
    "cam_height": 6.0, "cam_pitch_deg": 15.0, "cam_yaw_deg": 5.0, "focal": 110.0, "orig_scale": 1.25,
}
CAMERA_KEYS = ("cam_height", "cam_pitch_deg", "cam_yaw_deg", "focal", "orig_scale")
# every model key is a graph key (the image size comes from the input shape)
# (use_prior: bev_network_prior's key; bev_network's goldens predate it)
SMALL = dict({k: v for k, v in bm.R101_256.items() if k not in ("final_h", "final_w", "use_prior")}, **SMALL)


def model_config(cfg, shape):
    mc = {k: v for k, v in cfg.items() if k not in CAMERA_KEYS}
    mc["final_h"], mc["final_w"] = int(shape[2]), int(shape[3])
    return bm.make_config(mc)


def synthetic_intrinsics(cfg, final_hw):
    """K of the original image (final_hw * orig_scale), principal point at its centre (float64)."""
    s = cfg["orig_scale"]
    oh, ow = final_hw[0] * s, final_hw[1] * s
    return np.array([[cfg["focal"], 0, ow / 2], [0, cfg["focal"], oh / 2], [0, 0, 1]])


def synthetic_lidar2cam(cfg):
    """T_l2c (ego -> camera, float64) of the pitched, yawed camera at cam_height."""
    th, yw = math.radians(cfg["cam_pitch_deg"]), math.radians(cfg["cam_yaw_deg"])
    fwd = np.array([math.cos(th) * math.cos(yw), math.cos(th) * math.sin(yw), -math.sin(th)])
    right = np.array([math.sin(yw), -math.cos(yw), 0.0])
    down = np.cross(fwd, right)
    c2e = np.eye(4)
    c2e[:3, 0], c2e[:3, 1], c2e[:3, 2] = right, down, fwd
    c2e[:3, 3] = [0.0, 0.0, cfg["cam_height"]]
    return np.linalg.inv(c2e)


def synthetic_camera(cfg, final_hw, batch):
    """A pitched roadside camera over the ego ground: BEVHeight's mats dict (B, 1, 1, 4, 4)."""
    l2c = synthetic_lidar2cam(cfg)
    K = synthetic_intrinsics(cfg, final_hw)
    s = cfg["orig_scale"]
    cm = bev_geom.camera_mats(K, l2c)
    ida = torch.eye(4)
    ida[0, 0] = ida[1, 1] = 1.0 / s

    def rep(t):
        return t.reshape(1, 1, 1, 4, 4).repeat(batch, 1, 1, 1, 1)

    return {"sensor2ego_mats": rep(cm["sensor2ego"]), "intrin_mats": rep(cm["intrin"]), "ida_mats": rep(ida),
            "sensor2virtual_mats": rep(cm["sensor2virtual"]),
            "reference_heights": cm["reference_height"].reshape(1, 1, 1).repeat(batch, 1, 1),
            "bda_mat": torch.eye(4).reshape(1, 4, 4).repeat(batch, 1, 1)}


decode_cfg = bm.decode_cfg


def box_rows(boxes, scores, labels):
    """[M, 11] = x y z_bottom dx dy dz yaw vx vy score label."""
    return torch.cat([boxes, scores.view(-1, 1), labels.float().view(-1, 1)], 1)


def calibrate_(model, mc, cam_cfg, batch, seed, prior=None):
    """Makes a randomised model look trained for the synthetic camera: BatchNorm1d(27) stats near
    the camera vector (O(1) MLP inputs), and the head's output convs rescaled on a random image
    (and the given scene prior) so that regressions are O(1) and heatmap logits spread around -1
    (a few dozen candidates over the 0.1 score threshold). Returns (img, mats, cam_vec, geom) of
    that input."""
    mats = synthetic_camera(cam_cfg, (mc["final_h"], mc["final_w"]), batch)
    cam = bm.camera_vector(mats)
    g = _seeded(seed + 1)
    calibrate_camera_bn_(model.backbone.height_net.bn, cam, g)
    img = torch.randn(batch, 3, mc["final_h"], mc["final_w"], generator=g)
    geom = bm.geometry(model.backbone.frustum, mats)  # [B, 1, D, fH, fW, 3]
    preds = model(img, mats, None, geom, prior)
    rescale_heads_(model.head.task_heads, preds)
    return img, mats, cam, geom


def calibrate_camera_bn_(bn, cam, g):
    """HeightNet's BatchNorm1d(27) statistics near the camera vector cam [B, 27] (O(1) MLP inputs)."""
    bn.running_mean.copy_(cam[0] + torch.randn(27, generator=g) * (0.05 * cam[0].abs() + 0.05))
    bn.running_var.copy_((0.2 * cam[0].abs() + 0.5) ** 2)


def rescale_heads_(task_heads, preds):
    """Rescales each task branch's output conv so that, on the input that gave preds, regressions
    are O(1) and heatmap logits have mean -1, std 1.5."""
    for t, p in enumerate(preds):
        for k, v in p.items():
            conv = getattr(task_heads[t], k)[1]
            mean, std = v.mean(dim=(0, 2, 3)), v.std(dim=(0, 2, 3)) + 1e-6
            want_std, want_mean = (1.5, -1.0) if k == "heatmap" else (0.5 if k == "dim" else 1.0, 0.0)
            conv.weight.data.mul_((want_std / std).view(-1, 1, 1, 1))
            conv.bias.data.copy_((conv.bias.data - mean) * want_std / std + want_mean)


def reference_outputs(model, mc, img, mats, geom, prior=None):
    """Every stage tap, every task branch and the decoded boxes per sample."""
    taps = {}
    preds = model(img, mats, taps, geom, prior)
    outs = dict(taps)
    for t, p in enumerate(preds):
        for k, v in p.items():
            outs[f"task{t}.{k}"] = v
    for b, (boxes, scores, labels) in enumerate(bev_geom.get_bboxes(preds, decode_cfg(mc))):
        outs[f"boxes{b}"] = box_rows(boxes, scores, labels)
    return outs


def run_network(cfg, shape, seed):
    mc = model_config(cfg, shape)
    model = bm.randomize_(bm.BEVHeight(mc), seed).eval()
    img, mats, cam, geom = calibrate_(model, mc, cfg, int(shape[0]), seed)
    outs = reference_outputs(model, mc, img, mats, geom)
    inputs = {"img": img, "cam_vec": cam, "geom_xyz": geom[0, 0].contiguous()}
    return dict(model.state_dict()), inputs, outs


def run_network_prior(cfg, shape, seed):
    """bev_network with use_prior: the prior is a random image of its own (seed + 2), so an
    engine that drops or zeroes it misses every stage from C2 on."""
    mc = model_config(cfg, shape)
    assert mc["use_prior"], "bev_network_prior needs use_prior"
    model = bm.randomize_(bm.BEVHeight(mc), seed).eval()
    prior = torch.randn(int(shape[0]), 3, mc["final_h"], mc["final_w"], generator=_seeded(seed + 2))
    img, mats, cam, geom = calibrate_(model, mc, cfg, int(shape[0]), seed, prior)
    outs = reference_outputs(model, mc, img, mats, geom, prior)
    inputs = {"img": img, "prior": prior, "cam_vec": cam, "geom_xyz": geom[0, 0].contiguous()}
    return dict(model.state_dict()), inputs, outs


# Stage tolerances: float32 with different summation orders (and Winograd in the engine's
# default mode, see docs/perf.md) through up to ~60 conv layers of random weights. Boxes: centre
# 1e-3 m, size / yaw / score 1e-4 (as the issue asks), label exact.
NET_TOL = {"atol": 2e-4, "rtol": 2e-3, "nmse": 1e-6,
           "outputs": {f"boxes{b}": {"mode": "rows", "row_atol": [1e-3, 1e-3, 1e-3, 1e-4, 1e-4, 1e-4, 1e-4, 1e-4,
                                                                 1e-4, 1e-4, 0]} for b in range(4)}}

GRAPHS = {
    "bev_dcn": Graph(defaults={"groups": 4, "off_scale": 1.5}, run=run_dcn, input_shape="2,16,9,13",
                     tolerance={"atol": 1e-4, "rtol": 1e-4, "nmse": 1e-8},
                     doc="mmcv DCNv1 (DeformConv2dPack) via torchvision.ops.deform_conv2d"),
    "bev_network": Graph(defaults=SMALL, run=run_network, input_shape="2,3,64,128", tolerance=NET_TOL,
                         doc="whole BEVHeight graph, every stage + decoded boxes; image size from the input shape"),
    "bev_network_prior": Graph(defaults=dict(SMALL, use_prior=True), run=run_network_prior, input_shape="1,3,64,128",
                               tolerance=NET_TOL,
                               doc="bev_network with use_prior (6-channel stem: in/img + in/prior); input shape of the frame"),
}
