"""CenterPoint / BEVHeight targets and losses (training.md §1.2-1.4): Gaussian heatmaps with the
radius rule (the upstream r2 / r3 quirk kept), per-object regression rows [reg, z, log dims,
sin/cos yaw, vel], indices and masks; Gaussian focal loss + 0.25 x weighted L1, summed over tasks."""
import math

import numpy as np
import torch

MAX_OBJS = 500
CODE_WEIGHTS = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.5, 0.5]


def gaussian_radius(l, w, o=0.1):
    """min(r1, r2, r3) of mmdet3d's gaussian_radius (CornerNet form, r2 / r3 divided by 2)."""
    b1, c1 = l + w, w * l * (1 - o) / (1 + o)
    r1 = (b1 + math.sqrt(b1 * b1 - 4 * c1)) / 2
    b2, c2 = 2 * (l + w), (1 - o) * w * l
    r2 = (b2 + math.sqrt(b2 * b2 - 16 * c2)) / 2
    b3, c3 = -2 * o * (l + w), (o - 1) * w * l
    r3 = (b3 + math.sqrt(b3 * b3 - 16 * o * c3)) / 2
    return min(r1, r2, r3)


def gaussian_kernel(r):
    """(2r+1)^2 float64 kernel, sigma = (2r+1)/6, entries < eps * max zeroed."""
    d = np.arange(-r, r + 1, dtype=np.float64)
    sigma = (2 * r + 1) / 6
    g = np.exp(-(d[None, :] ** 2 + d[:, None] ** 2) / (2 * sigma * sigma))
    g[g < np.finfo(g.dtype).eps * g.max()] = 0
    return g


def draw_gaussian(hm, ix, iy, r):
    """Max-composite the kernel at (ix, iy) into hm (H, W float32 numpy), clipped to the map."""
    g = gaussian_kernel(r)
    H, W = hm.shape
    left, right, top, bottom = min(ix, r), min(W - ix, r + 1), min(iy, r), min(H - iy, r + 1)
    patch = hm[iy - top:iy + bottom, ix - left:ix + right]
    gp = g[r - top:r + bottom, r - left:r + right]
    np.maximum(patch, gp.astype(np.float32), out=patch)


def target_geometry(cfg):
    """(pc_range_xy, voxel size of the target grid, out_size_factor, H, W). The target grid is
    the BEV grid: voxel = x_bound step / out_size_factor (training.md §7.2 rules)."""
    osf = cfg["out_size_factor"]
    vx, vy = cfg["x_bound"][2] / osf, cfg["y_bound"][2] / osf
    W = int(round((cfg["x_bound"][1] - cfg["x_bound"][0]) / cfg["x_bound"][2]))
    H = int(round((cfg["y_bound"][1] - cfg["y_bound"][0]) / cfg["y_bound"][2]))
    return (cfg["x_bound"][0], cfg["y_bound"][0]), (vx, vy), osf, H, W


def sample_targets(boxes, labels, cfg, min_radius=2, overlap=0.1):
    """One sample. boxes [N, 9] (x y z_centre dx dy dz yaw vx vy, ego), labels [N] global head
    labels -> per task (heatmap [n_t, H, W], anno [500, 10], ind [500] int64, mask [500] uint8)."""
    (px, py), (vx, vy), osf, H, W = target_geometry(cfg)
    boxes = np.asarray(boxes, dtype=np.float32).reshape(-1, 9)
    labels = np.asarray(labels).reshape(-1)
    out, offset = [], 0
    for task in cfg["tasks"]:
        n_t = len(task)
        hm = np.zeros((n_t, H, W), dtype=np.float32)
        anno = np.zeros((MAX_OBJS, 10), dtype=np.float32)
        ind = np.zeros(MAX_OBJS, dtype=np.int64)
        mask = np.zeros(MAX_OBJS, dtype=np.uint8)
        sel = [i for i in range(len(labels)) if offset <= labels[i] < offset + n_t]
        for k, i in enumerate(sel[:MAX_OBJS]):
            b = boxes[i]
            w, l = b[3] / vx / osf, b[4] / vy / osf
            if w <= 0 or l <= 0:
                continue
            r = max(min_radius, int(gaussian_radius(l, w, overlap)))
            cx, cy = (b[0] - px) / vx / osf, (b[1] - py) / vy / osf
            ix, iy = int(np.float32(cx)), int(np.float32(cy))  # truncation toward zero
            if not (0 <= ix < W and 0 <= iy < H):
                continue
            draw_gaussian(hm[labels[i] - offset], ix, iy, r)
            ind[k] = iy * W + ix
            mask[k] = 1
            anno[k] = [cx - ix, cy - iy, b[2], math.log(b[3]), math.log(b[4]), math.log(b[5]),
                       math.sin(b[6]), math.cos(b[6]), b[7], b[8]]
        out.append((hm, anno, ind, mask))
        offset += n_t
    return out


def batch_targets(gt_boxes, gt_labels, cfg):
    """Lists over the batch -> per task dict heatmap (B, n_t, H, W), anno (B, 500, 10), ind, mask."""
    per = [sample_targets(b.numpy(), l.numpy(), cfg) for b, l in zip(gt_boxes, gt_labels)]
    out = []
    for t in range(len(cfg["tasks"])):
        out.append(dict(heatmap=torch.from_numpy(np.stack([p[t][0] for p in per])),
                        anno=torch.from_numpy(np.stack([p[t][1] for p in per])),
                        ind=torch.from_numpy(np.stack([p[t][2] for p in per])),
                        mask=torch.from_numpy(np.stack([p[t][3] for p in per]))))
    return out


def gaussian_focal_loss(logits, target, alpha=2.0, gamma=4.0):
    """Sum over cells of mmdet's GaussianFocalLoss on p = clamp(sigmoid, 1e-4, 1 - 1e-4)."""
    p = logits.sigmoid().clamp(1e-4, 1 - 1e-4)
    pos = target.eq(1).float()
    pos_loss = -(p + 1e-12).log() * (1 - p).pow(alpha) * pos
    neg_loss = -(1 - p + 1e-12).log() * p.pow(alpha) * (1 - target).pow(gamma)
    return (pos_loss + neg_loss).sum()


def detection_loss(preds, targets):
    """Σ_t [GaussianFocal / max(N_pos, 1) + 0.25 Σ w |pred - target| / max(Σ mask, 1e-4)].
    Returns (total, dict of per-part floats: hm, bbox)."""
    total = 0.0
    hm_sum, bb_sum = 0.0, 0.0
    cw = torch.tensor(CODE_WEIGHTS)
    for pred, tg in zip(preds, targets):
        n_pos = max(float(tg["heatmap"].eq(1).sum()), 1.0)
        l_hm = gaussian_focal_loss(pred["heatmap"], tg["heatmap"]) / n_pos
        reg = torch.cat([pred["reg"], pred["height"], pred["dim"], pred["rot"], pred["vel"]], 1)
        B, C, H, W = reg.shape
        reg = reg.permute(0, 2, 3, 1).reshape(B, H * W, C)
        g = reg.gather(1, tg["ind"][..., None].expand(-1, -1, C))
        mask = tg["mask"].float()
        tgt = tg["anno"]
        w = mask[..., None] * (~torch.isnan(tgt)).float() * cw
        n_reg = max(float(mask.sum()), 1e-4)
        l_bb = 0.25 * (w * (g - torch.nan_to_num(tgt)).abs()).sum() / n_reg
        total = total + l_hm + l_bb
        hm_sum += float(l_hm)
        bb_sum += float(l_bb)
    return total, dict(hm=hm_sum, bbox=bb_sum)
