"""DINO (2D detector) training for reference/train.py --config dino_tiny (training.md §5): the
training forward over p3d_ref.dino's modules with contrastive denoising queries (§5.5) and the
encoder (interm) output, the Hungarian matcher (§5.2, scipy), focal + L1 + GIoU losses with weights
1 / 5 / 2 on the final, auxiliary, interm and DN groups (§5.3-5.4), the §5.8 init and freezing,
AdamW 1e-4 (backbone 1e-5), wd 1e-4, clip 0.1, StepLR."""
import copy
import math

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
from scipy.optimize import linear_sum_assignment

from p3d_ref import dino as dn
from p3d_ref import train_data as td
from p3d_ref.attention import gen_sineembed_for_position
from p3d_ref.dino_transformer import gen_encoder_output_proposals, inverse_sigmoid

# The DAIR-V2X-I classes in the order of Pro3D's prompt_classes: the detector's class names are the
# prompt classes by name (docs/training.md "DINO"). SUPERCLASSES (--set '{"class_names": [...]}')
# train a 3-class detector whose ids are the Pro3D 3D task order.
DAIR_CLASSES = ["car", "truck", "van", "bus", "pedestrian", "cyclist", "tricyclist", "motorcyclist", "barrowlist"]
SUPERCLASSES = ["vehicle", "cyclist", "pedestrian"]
SUPER_OF = {"car": 0, "van": 0, "truck": 0, "bus": 0, "cyclist": 1, "tricyclist": 1, "motorcyclist": 1,
            "barrowlist": 1, "pedestrian": 2}
DINO_TINY = {"num_classes": 9, "class_names": DAIR_CLASSES, "d_model": 64, "nheads": 8, "dim_feedforward": 256,
             "enc_layers": 2, "dec_layers": 2, "num_queries": 30, "num_select": 30, "backbone_depth": 18,
             "backbone_width": 32, "gn_groups": 32, "resize_short": 128, "resize_max": 224}
DN = dict(dn_number=100, label_noise=0.5, box_noise=1.0)  # box noise 1.0: the released script (§5.5)
W_CE, W_BBOX, W_GIOU = 1.0, 5.0, 2.0


def build(cfg, train_backbone_all=False):
    """DINO with the §5.8 init: class bias -log(99), last bbox layer zero, input_proj xavier, the
    transformer's matrices xavier then MSDeformAttn's own init, level_embed N(0, 1); backbone stem +
    layer1 frozen (FrozenBN everywhere) unless train_backbone_all (a randomly initialised backbone)."""
    m = dn.DINO(cfg)
    for p in m.transformer.parameters():
        if p.dim() > 1:
            nn.init.xavier_uniform_(p)
    for mod in m.transformer.modules():
        if hasattr(mod, "_reset_parameters") and mod is not m.transformer:
            mod._reset_parameters()
    nn.init.normal_(m.transformer.level_embed)
    for proj in m.input_proj:
        nn.init.xavier_uniform_(proj[0].weight, gain=1)
        nn.init.zeros_(proj[0].bias)
    for ce in (m.class_embed[0], m.transformer.enc_out_class_embed):
        nn.init.constant_(ce.bias, -math.log(99.0))
    for be in (m.bbox_embed[0], m.transformer.enc_out_bbox_embed):
        nn.init.zeros_(be.layers[-1].weight)
        nn.init.zeros_(be.layers[-1].bias)
    for name, p in m.backbone.named_parameters():
        if not train_backbone_all and not any(k in name for k in ("layer2", "layer3", "layer4")):
            p.requires_grad_(False)
    return m


def param_groups(m, lr, lr_backbone):
    bb = [p for n, p in m.named_parameters() if "backbone" in n and p.requires_grad]
    rest = [p for n, p in m.named_parameters() if "backbone" not in n and p.requires_grad]
    return [{"params": rest, "lr": lr}, {"params": bb, "lr": lr_backbone}]


# ---------------------------------------------------------------------------------------------
# data

class DinoSet:
    """Frames of a split -> (image [3, h, w] DINO-normalised, targets labels / boxes cxcywh in
    [0, 1]); horizontal flip p = 0.5 with aug (the rest of §5.1's multi-scale crop is [D] off for
    the fixed-size tiny input)."""

    def __init__(self, root, split, cfg, aug, seed, cache_mb=td.DEFAULT_CACHE_MB):
        self.frames = td.read_dataset(root, split)
        names = list(cfg["class_names"])
        self.class_of = dict(SUPER_OF) if names == SUPERCLASSES else {c: i for i, c in enumerate(names)}
        for f in self.frames:
            for o in f["objects"]:
                if o["type"] not in self.class_of:
                    raise td.DataError(f"{root}/label/camera/{f['id']}.json: class '{o['type']}' is not in the "
                                       f"class map {sorted(self.class_of)}")
        self.cfg, self.aug, self.seed, self.cache = cfg, aug, seed, td.FrameCache(cache_mb)

    def __len__(self):
        return len(self.frames)

    def sample(self, i, epoch):
        f = self.frames[i]
        if i not in self.cache:
            img = td.read_image(f["image"])
            H, W = img.shape[:2]
            x = dn.preprocess(img, self.cfg)[0]
            lab, box = [], []
            for o in f["objects"]:
                x0, y0, x1, y1 = o["box2d"]
                x0, x1 = max(0.0, min(x0, W)), max(0.0, min(x1, W))
                y0, y1 = max(0.0, min(y0, H)), max(0.0, min(y1, H))
                if x1 > x0 and y1 > y0:
                    lab.append(self.class_of[o["type"]])
                    box.append([(x0 + x1) / 2 / W, (y0 + y1) / 2 / H, (x1 - x0) / W, (y1 - y0) / H])
            item = (x, torch.tensor(lab, dtype=torch.long), torch.tensor(box, dtype=torch.float32).reshape(-1, 4))
            self.cache[i] = item  # kept while the cache budget lasts
        else:
            item = self.cache[i]
        x, lab, box = item
        if self.aug and np.random.default_rng([self.seed, epoch, i]).random() < 0.5:
            x = x.flip(-1)
            box = box.clone()
            box[:, 0] = 1 - box[:, 0]
        return x, {"labels": lab, "boxes": box}


# ---------------------------------------------------------------------------------------------
# boxes, matcher, losses

def xyxy(b):
    cx, cy, w, h = b.unbind(-1)
    return torch.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], -1)


def cxcywh(b):
    x0, y0, x1, y1 = b.unbind(-1)
    return torch.stack([(x0 + x1) / 2, (y0 + y1) / 2, x1 - x0, y1 - y0], -1)


def giou(a, b):
    """Pairwise GIoU of xyxy boxes a [N, 4], b [M, 4] -> [N, M]."""
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    lt = torch.max(a[:, None, :2], b[None, :, :2])
    rb = torch.min(a[:, None, 2:], b[None, :, 2:])
    inter = (rb - lt).clamp(min=0).prod(-1)
    union = area_a[:, None] + area_b[None] - inter
    iou = inter / union
    lt2 = torch.min(a[:, None, :2], b[None, :, :2])
    rb2 = torch.max(a[:, None, 2:], b[None, :, 2:])
    hull = (rb2 - lt2).clamp(min=0).prod(-1)
    return iou - (hull - union) / hull


@torch.no_grad()
def match(logits, boxes, targets, alpha=0.25, gamma=2.0):
    """§5.2: per image (query idx, gt idx) minimising 5 L1 + 2 focal class + 2 (-GIoU)."""
    out = []
    for b, t in enumerate(targets):
        if t["labels"].numel() == 0:
            out.append((torch.zeros(0, dtype=torch.long), torch.zeros(0, dtype=torch.long)))
            continue
        p = logits[b].sigmoid()
        neg = (1 - alpha) * p ** gamma * (-(1 - p + 1e-8).log())
        pos = alpha * (1 - p) ** gamma * (-(p + 1e-8).log())
        c_cls = pos[:, t["labels"]] - neg[:, t["labels"]]
        c_l1 = torch.cdist(boxes[b], t["boxes"], p=1)
        c_giou = -giou(xyxy(boxes[b]), xyxy(t["boxes"]))
        C = 5 * c_l1 + 2 * c_cls + 2 * c_giou
        r, c = linear_sum_assignment(C.numpy())
        out.append((torch.as_tensor(r, dtype=torch.long), torch.as_tensor(c, dtype=torch.long)))
    return out


def focal(logits, onehot, num_boxes, alpha=0.25, gamma=2.0):
    p = logits.sigmoid()
    ce = F.binary_cross_entropy_with_logits(logits, onehot, reduction="none")
    p_t = p * onehot + (1 - p) * (1 - onehot)
    loss = ce * (1 - p_t) ** gamma * (alpha * onehot + (1 - alpha) * (1 - onehot))
    return loss.sum() / num_boxes


def group_loss(logits, boxes, targets, indices, num_boxes):
    """(loss_ce, loss_bbox, loss_giou) of one output group with the given (query, gt) indices."""
    onehot = torch.zeros_like(logits)
    pb, tb = [], []
    for b, (qi, gi) in enumerate(indices):
        onehot[b, qi, targets[b]["labels"][gi]] = 1.0
        pb.append(boxes[b, qi])
        tb.append(targets[b]["boxes"][gi])
    pb, tb = torch.cat(pb), torch.cat(tb)
    l_ce = focal(logits, onehot, num_boxes)
    l_bb = (pb - tb).abs().sum() / num_boxes
    l_gi = (1 - torch.diag(giou(xyxy(pb), xyxy(tb)))).sum() / num_boxes if pb.numel() else pb.sum()
    return l_ce, l_bb, l_gi


# ---------------------------------------------------------------------------------------------
# contrastive denoising (§5.5)

def prepare_dn(targets, m, gen):
    """-> (content [bs, pad, d], box logits [bs, pad, 4], attn mask [pad+Q, pad+Q] bool, meta) or None."""
    nums = [int(t["labels"].numel()) for t in targets]
    M = max(nums)
    if M == 0:
        return None
    n = 2 * DN["dn_number"]
    G = n // (2 * M) if n >= 100 else n
    G = max(G, 1)
    pad = 2 * G * M
    labels = torch.cat([t["labels"] for t in targets])
    boxes = torch.cat([t["boxes"] for t in targets])
    bid = torch.cat([torch.full((k,), b, dtype=torch.long) for b, k in enumerate(nums)])
    j = torch.cat([torch.arange(k) for k in nums])
    N = labels.numel()
    k_lab = labels.repeat(2 * G)
    k_box = boxes.repeat(2 * G, 1)
    k_bid = bid.repeat(2 * G)
    chosen = torch.rand(k_lab.shape, generator=gen) < DN["label_noise"] * 0.5
    k_lab = torch.where(chosen, torch.randint(0, m.cfg["num_classes"], k_lab.shape, generator=gen), k_lab)
    neg = (torch.arange(2 * G).repeat_interleave(N) % 2 == 1)
    xy = xyxy(k_box)
    diff = torch.cat([k_box[:, 2:] / 2, k_box[:, 2:] / 2], 1)
    sign = torch.randint(0, 2, xy.shape, generator=gen).float() * 2 - 1
    part = torch.rand(xy.shape, generator=gen) + neg[:, None].float()
    xy = (xy + sign * part * diff * DN["box_noise"]).clamp(0, 1)
    k_box = cxcywh(xy)
    d = m.cfg["d_model"]
    bs = len(targets)
    content = torch.zeros(bs, pad, d)
    boxlog = torch.zeros(bs, pad, 4)
    slot = torch.arange(2 * G).repeat_interleave(N) * M + j.repeat(2 * G)
    content[k_bid, slot] = m.label_enc(k_lab)
    boxlog[k_bid, slot] = inverse_sigmoid(k_box)
    Q = m.cfg["num_queries"]
    mask = torch.zeros(pad + Q, pad + Q, dtype=torch.bool)
    mask[pad:, :pad] = True
    for g in range(G):
        lo, hi = 2 * M * g, 2 * M * (g + 1)
        mask[lo:hi, :lo] = True
        mask[lo:hi, hi:pad] = True
    return content, boxlog, mask, dict(pad=pad, G=G, M=M)


def dn_indices(targets, meta):
    """Positive DN slots g·2M + j <-> GT j per image."""
    out = []
    for t in targets:
        k = int(t["labels"].numel())
        jj = torch.arange(k).repeat(meta["G"])
        q = (torch.arange(meta["G"]) * 2 * meta["M"]).repeat_interleave(k) + jj
        out.append((q, jj))
    return out


# ---------------------------------------------------------------------------------------------
# training forward

def forward_train(m, x, targets, gen):
    """-> dict layers: list of (logits, boxes) of the matching queries per decoder layer, dn: the
    same for the DN queries (or None), interm: (logits, boxes) of the top-k encoder proposals, meta."""
    mask = torch.zeros(x.shape[0], x.shape[2], x.shape[3], dtype=torch.bool)
    feats, poss = m.backbone(x, mask)
    srcs, masks = [], []
    for lv, (f, mk) in enumerate(feats):
        srcs.append(m.input_proj[lv](f))
        masks.append(mk)
    for lv in range(len(srcs), m.num_feature_levels):
        src = m.input_proj[lv](feats[-1][0] if lv == len(feats) else srcs[-1])
        mk = F.interpolate(mask[None].float(), size=src.shape[-2:]).to(torch.bool)[0]
        srcs.append(src)
        masks.append(mk)
        poss.append(m.backbone[1](mk).to(src.dtype))
    T = m.transformer
    sf, mf, pf, shapes = [], [], [], []
    for lv, (src, mk, pe) in enumerate(zip(srcs, masks, poss)):
        shapes.append(src.shape[2:])
        sf.append(src.flatten(2).transpose(1, 2))
        mf.append(mk.flatten(1))
        pf.append(pe.flatten(2).transpose(1, 2) + T.level_embed[lv].view(1, 1, -1))
    sf, mf, pf = torch.cat(sf, 1), torch.cat(mf, 1), torch.cat(pf, 1)
    shapes = torch.as_tensor([tuple(s) for s in shapes], dtype=torch.long)
    lsi = torch.cat((shapes.new_zeros((1,)), shapes.prod(1).cumsum(0)[:-1]))
    vr = torch.stack([T.get_valid_ratio(mk) for mk in masks], 1)
    memory = T.encoder(sf, pf, shapes, lsi, vr, mf)
    om, op = gen_encoder_output_proposals(memory, mf, shapes)
    om = T.enc_output_norm(T.enc_output(om))
    enc_class = T.enc_out_class_embed(om)
    enc_coord = T.enc_out_bbox_embed(om) + op
    Q = T.num_queries
    topk = torch.topk(enc_class.max(-1)[0], Q, dim=1)[1]
    ref_und = torch.gather(enc_coord, 1, topk.unsqueeze(-1).repeat(1, 1, 4))
    tgt_und = torch.gather(om, 1, topk.unsqueeze(-1).repeat(1, 1, om.shape[-1]))
    interm = (T.enc_out_class_embed(tgt_und), ref_und.sigmoid())
    bs = x.shape[0]
    tgt = T.tgt_embed.weight[None].repeat(bs, 1, 1)
    ref = ref_und.detach()
    dnq = prepare_dn(targets, m, gen)
    attn = None
    pad = 0
    if dnq is not None:
        content, boxlog, attn, meta = dnq
        pad = meta["pad"]
        tgt, ref = torch.cat([content, tgt], 1), torch.cat([boxlog, ref], 1)
    dec = T.decoder
    out, rp = tgt.transpose(0, 1), ref.transpose(0, 1).sigmoid()
    mem, pos = memory.transpose(0, 1), pf.transpose(0, 1)
    refs, hs = [rp], []
    for lid, layer in enumerate(dec.layers):
        rpi = rp[:, :, None] * torch.cat([vr, vr], -1)[None, :]
        qpos = dec.ref_point_head(gen_sineembed_for_position(rpi[:, :, 0, :], dec.d_model // 2))
        q = out + qpos
        out = layer.norm2(out + layer.self_attn(q, q, out, attn_mask=attn)[0])
        t2 = layer.cross_attn((out + qpos).transpose(0, 1), rpi.transpose(0, 1).contiguous(), mem.transpose(0, 1),
                              shapes, lsi, mf).transpose(0, 1)
        out = layer.norm1(out + t2)
        out = layer.norm3(out + layer.linear2(F.relu(layer.linear1(out))))
        new = (dec.bbox_embed[lid](out) + inverse_sigmoid(rp)).sigmoid()
        rp = new.detach()
        refs.append(new)
        hs.append(dec.norm(out).transpose(0, 1))
    hs[0] = hs[0] + m.label_enc.weight[0, 0] * 0.0
    layers, dns = [], []
    for lid, h in enumerate(hs):
        b = (m.bbox_embed[lid](h) + inverse_sigmoid(refs[lid].transpose(0, 1))).sigmoid()
        lg = m.class_embed[lid](h)
        layers.append((lg[:, pad:], b[:, pad:]))
        dns.append((lg[:, :pad], b[:, :pad]))
    return dict(layers=layers, dn=dns if dnq is not None else None, interm=interm,
                meta=dnq[3] if dnq is not None else None)


def criterion(out, targets):
    """Weighted sum of every group (§5.4) -> (total, dict of the final-layer and DN parts)."""
    num = max(sum(int(t["labels"].numel()) for t in targets), 1)
    total, logs = 0.0, {}
    groups = [(f"_{i}" if i < len(out["layers"]) - 1 else "", lg, b) for i, (lg, b) in enumerate(out["layers"])]
    groups.append(("_interm", *out["interm"]))
    for name, lg, b in groups:
        ce, bb, gi = group_loss(lg, b, targets, match(lg, b, targets), num)
        total = total + W_CE * ce + W_BBOX * bb + W_GIOU * gi
        logs.update({f"ce{name}": float(ce), f"bbox{name}": float(bb), f"giou{name}": float(gi)})
    if out["dn"] is not None:
        idx = dn_indices(targets, out["meta"])
        for i, (lg, b) in enumerate(out["dn"]):
            ce, bb, gi = group_loss(lg, b, targets, idx, num * out["meta"]["G"])
            total = total + W_CE * ce + W_BBOX * bb + W_GIOU * gi
            if i == len(out["dn"]) - 1:
                logs.update(ce_dn=float(ce), bbox_dn=float(bb), giou_dn=float(gi))
    return total, logs


def collate(samples):
    return torch.stack([s[0] for s in samples]), [s[1] for s in samples]


def make_config(overrides):
    cfg = copy.deepcopy(DINO_TINY)
    cfg.update(overrides)
    if "class_names" in overrides and "num_classes" not in overrides:
        cfg["num_classes"] = len(cfg["class_names"])
    if len(cfg["class_names"]) != cfg["num_classes"]:
        raise ValueError(f"class_names has {len(cfg['class_names'])} names, num_classes is {cfg['num_classes']}")
    return dn.full_config(cfg)
