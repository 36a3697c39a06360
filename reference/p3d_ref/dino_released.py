"""Test helper: a DINO state dict spelled out key by key as the released IDEA-Research/DINO
checkpoints name them (docs/dino.md, "Key mapping"), written independently of the reference modules so
that a naming drift in dino.py is caught by strict loading.

  python3 -m p3d_ref.dino_released make --config JSON --seed S --out ckpt.pth [--wrap]
      (--wrap saves {"model": state_dict} as the released files do)
  python3 -m p3d_ref.dino_released detect --pth ckpt.pth --image I --config JSON --out ref.json
      (the reference's detect2d: same JSON as `pro3d detect2d`)
  python3 -m p3d_ref.dino_released compare ref.json engine.json [--box-tol PX] [--score-tol S]"""
import argparse
import json

_DEPTHS = {18: ("basic", [2, 2, 2, 2]), 34: ("basic", [3, 4, 6, 3]), 50: ("bottleneck", [3, 4, 6, 3]),
           101: ("bottleneck", [3, 4, 23, 3])}


def vit_shapes(c, out):
    """The ViT backbone's keys (docs/dino.md "ViT backbone": backbone.0.net.* as timm/detectron2 name
    a ViT, backbone.0.simfp_{s}.* as detectron2's SimpleFeaturePyramid); returns the pyramid widths."""
    D, G, M, C = c["vit_dim"], c["vit_pretrain_grid"], c["vit_mlp_dim"], c["vit_sfp_channels"]
    n = "backbone.0.net"
    out[n + ".patch_embed.proj.weight"] = (D, 3, c["vit_patch"], c["vit_patch"])
    out[n + ".patch_embed.proj.bias"] = (D,)
    out[n + ".pos_embed"] = (1, 1 + G * G, D)
    if c["vit_use_cls_token"]:
        out[n + ".cls_token"] = (1, 1, D)
    for i in range(c["vit_depth"]):
        p = f"{n}.blocks.{i}"
        for k, shp in ((".norm1.weight", (D,)), (".norm1.bias", (D,)), (".attn.qkv.weight", (3 * D, D)),
                       (".attn.qkv.bias", (3 * D,)), (".attn.proj.weight", (D, D)), (".attn.proj.bias", (D,)),
                       (".norm2.weight", (D,)), (".norm2.bias", (D,)), (".mlp.fc1.weight", (M, D)),
                       (".mlp.fc1.bias", (M,)), (".mlp.fc2.weight", (D, M)), (".mlp.fc2.bias", (D,))):
            out[p + k] = shp
    if c["vit_final_norm"]:
        out[n + ".norm.weight"] = (D,)
        out[n + ".norm.bias"] = (D,)
    stage = {4.0: 2, 2.0: 3, 1.0: 4, 0.5: 5}  # log2(16 / scale)
    for sc in c["vit_scale_factors"]:
        p = f"backbone.0.simfp_{stage[float(sc)]}"
        j, od = 0, D
        if sc == 4.0:
            out[p + ".0.weight"] = (D, D // 2, 2, 2); out[p + ".0.bias"] = (D // 2,)
            out[p + ".1.weight"] = (D // 2,); out[p + ".1.bias"] = (D // 2,)
            out[p + ".3.weight"] = (D // 2, D // 4, 2, 2); out[p + ".3.bias"] = (D // 4,)
            j, od = 4, D // 4
        elif sc == 2.0:
            out[p + ".0.weight"] = (D, D // 2, 2, 2); out[p + ".0.bias"] = (D // 2,)
            j, od = 1, D // 2
        elif sc == 0.5:
            j = 1
        out[f"{p}.{j}.weight"] = (C, od, 1, 1)
        out[f"{p}.{j}.norm.weight"] = (C,); out[f"{p}.{j}.norm.bias"] = (C,)
        out[f"{p}.{j + 1}.weight"] = (C, C, 3, 3)
        out[f"{p}.{j + 1}.norm.weight"] = (C,); out[f"{p}.{j + 1}.norm.bias"] = (C,)
    return [C] * (len(c["vit_scale_factors"]) + (1 if c["vit_top_block"] == "maxpool" else 0))


def released_shapes(cfg):
    from p3d_ref import dino as D
    c = D.full_config(cfg)
    d, L, M, C, Q, F = c["d_model"], c["num_levels"], c["nheads"], c["num_classes"], c["num_queries"], c["dim_feedforward"]
    out = {}

    def lin(p, i, o):
        out[p + ".weight"] = (o, i)
        out[p + ".bias"] = (o,)

    def ln(p, n=d):
        out[p + ".weight"] = (n,)
        out[p + ".bias"] = (n,)

    def bn(p, n):  # FrozenBatchNorm2d buffers (no num_batches_tracked)
        for s in ("weight", "bias", "running_mean", "running_var"):
            out[f"{p}.{s}"] = (n,)

    def mlp(p, i, h, o, n):
        dims = [i] + [h] * (n - 1) + [o]
        for k in range(n):
            lin(f"{p}.layers.{k}", dims[k], dims[k + 1])

    def msda(p, pts):
        lin(p + ".sampling_offsets", d, M * L * pts * 2)
        lin(p + ".attention_weights", d, M * L * pts)
        lin(p + ".value_proj", d, d)
        lin(p + ".output_proj", d, d)

    if c["backbone"] == "vit":
        chans = vit_shapes(c, out)
    else:
        b = "backbone.0.body"
        w = c["backbone_width"]
        kind, blocks = _DEPTHS[c["backbone_depth"]]
        exp = 4 if kind == "bottleneck" else 1
        out[b + ".conv1.weight"] = (w, 3, 7, 7)
        bn(b + ".bn1", w)
        cin = w
        stage_out = []
        for s, n in enumerate(blocks):
            planes = w * 2 ** s
            for k in range(n):
                p = f"{b}.layer{s + 1}.{k}"
                if kind == "bottleneck":
                    out[p + ".conv1.weight"] = (planes, cin, 1, 1); bn(p + ".bn1", planes)
                    out[p + ".conv2.weight"] = (planes, planes, 3, 3); bn(p + ".bn2", planes)
                    out[p + ".conv3.weight"] = (planes * 4, planes, 1, 1); bn(p + ".bn3", planes * 4)
                else:
                    out[p + ".conv1.weight"] = (planes, cin, 3, 3); bn(p + ".bn1", planes)
                    out[p + ".conv2.weight"] = (planes, planes, 3, 3); bn(p + ".bn2", planes)
                if k == 0 and (s > 0 or cin != planes * exp):
                    out[p + ".downsample.0.weight"] = (planes * exp, cin, 1, 1)
                    bn(p + ".downsample.1", planes * exp)
                cin = planes * exp
            stage_out.append(cin)
        chans = [stage_out[i] for i in c["return_interm_indices"]]
    for l in range(L):
        if l < len(chans):
            out[f"input_proj.{l}.0.weight"] = (d, chans[l], 1, 1)
        else:
            out[f"input_proj.{l}.0.weight"] = (d, chans[-1] if l == len(chans) else d, 3, 3)
        out[f"input_proj.{l}.0.bias"] = (d,)
        ln(f"input_proj.{l}.1")
    t = "transformer"
    out[t + ".level_embed"] = (L, d)
    for i in range(c["enc_layers"]):
        p = f"{t}.encoder.layers.{i}"
        msda(p + ".self_attn", c["enc_points"])
        ln(p + ".norm1"); lin(p + ".linear1", d, F); lin(p + ".linear2", F, d); ln(p + ".norm2")
    for i in range(c["dec_layers"]):
        p = f"{t}.decoder.layers.{i}"
        msda(p + ".cross_attn", c["dec_points"])
        ln(p + ".norm1")
        out[p + ".self_attn.in_proj_weight"] = (3 * d, d)
        out[p + ".self_attn.in_proj_bias"] = (3 * d,)
        lin(p + ".self_attn.out_proj", d, d)
        ln(p + ".norm2"); lin(p + ".linear1", d, F); lin(p + ".linear2", F, d); ln(p + ".norm3")
    ln(t + ".decoder.norm")
    mlp(t + ".decoder.ref_point_head", 2 * d, d, d, 2)
    out[t + ".tgt_embed.weight"] = (Q, d)
    lin(t + ".enc_output", d, d)
    ln(t + ".enc_output_norm")
    lin(t + ".enc_out_class_embed", d, C)
    mlp(t + ".enc_out_bbox_embed", d, d, 4, 3)
    out["label_enc.weight"] = (c["dn_labelbook_size"] + 1, d)
    return out


def released_state_dict(cfg, seed):
    """Random tensors under the released names; the shared heads repeated (same values) under
    class_embed.{i}, bbox_embed.{i} and transformer.decoder.{class,bbox}_embed.{i}."""
    import torch
    from p3d_ref import dino as D
    c = D.full_config(cfg)
    d = c["d_model"]
    g = torch.Generator().manual_seed(seed)
    sd = {}
    for k, shp in released_shapes(cfg).items():
        fan = shp[1] if len(shp) > 1 else 1
        for s in shp[2:]:
            fan *= s
        if k.endswith("running_var"):
            v = torch.rand(shp, generator=g) * 0.5 + 0.75
        elif len(shp) == 1 and (k.endswith("weight")):
            v = 1 + 0.1 * torch.randn(shp, generator=g)
        elif len(shp) == 1:
            v = 0.1 * torch.randn(shp, generator=g)
        else:
            v = torch.randn(shp, generator=g) / max(fan, 1) ** 0.5
        if "sampling_offsets.bias" in k:
            v = 2 * torch.randn(shp, generator=g)
        if k.endswith("pos_embed") or k.endswith("cls_token"):
            v = 0.5 * torch.randn(shp, generator=g)
        if k.endswith("tgt_embed.weight") or k.endswith("level_embed"):
            v = torch.randn(shp, generator=g)
        sd[k] = v
    cls = {"weight": torch.randn(c["num_classes"], d, generator=g) / d ** 0.5,
           "bias": 0.1 * torch.randn(c["num_classes"], generator=g)}
    box = {}
    for k, (i, o) in enumerate([(d, d), (d, d), (d, 4)]):
        box[f"layers.{k}.weight"] = torch.randn(o, i, generator=g) / i ** 0.5
        box[f"layers.{k}.bias"] = 0.1 * torch.randn(o, generator=g)
    for i in range(c["dec_layers"]):
        for pre in (f"class_embed.{i}", f"transformer.decoder.class_embed.{i}"):
            for s, v in cls.items():
                sd[f"{pre}.{s}"] = v.clone()
        for pre in (f"bbox_embed.{i}", f"transformer.decoder.bbox_embed.{i}"):
            for s, v in box.items():
                sd[f"{pre}.{s}"] = v.clone()
    return sd


def ref_detect(pth, image, overrides, out_json, thresh_json=None, exif_rotate=False):
    """The reference's detect2d: same config inference as export, strict load, OpenCV
    preprocessing, DINO forward, PostProcess at the original size; writes the CLI's JSON.
    thresh_json: also write the detections with score >= the median score there, and print
    that threshold (to test --score-thresh)."""
    import cv2
    import torch
    from p3d_ref import dino as D
    from p3d_ref import export_dino
    sd = D.load_state_dict_file(pth)
    cfg = export_dino.infer_config(sd)
    cfg.update(overrides)
    model = D.DINO(cfg).eval()
    model.load_state_dict(sd, strict=True)
    # pixels as stored (PIL's Image.open ignores EXIF Orientation), as the engine by default
    img = cv2.imread(image, cv2.IMREAD_COLOR if exif_rotate else cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION)
    torch.set_num_threads(1)
    with torch.no_grad():
        x = D.preprocess(img, model.cfg)
        logits, boxes = model(x)
        dets = D.post_process(logits, boxes, torch.tensor([[img.shape[0], img.shape[1]]]), model.cfg["num_select"])[0]
    names = model.cfg.get("class_names")
    rows = dets.tolist()

    def write(path, thresh):
        out = {"image": image, "width": img.shape[1], "height": img.shape[0], "detections": []}
        for r in rows:
            if r[4] < thresh:
                continue
            c = int(r[5])
            out["detections"].append({"box": r[:4], "class_id": c, "class_name": names[c] if names else str(c),
                                      "score": r[4]})
        with open(path, "w") as f:
            json.dump(out, f)
    write(out_json, 0.0)
    if thresh_json:
        scores = sorted(r[4] for r in rows)
        m = len(scores) // 2  # midway between two scores: robust to 1e-7 engine differences
        t = 0.5 * (scores[m - 1] + scores[m]) if m > 0 else 0.0
        write(thresh_json, t)
        print(f"{t:.9g}")


def compare(ref_json, eng_json, box_tol, score_tol):
    """Detections as sets: every reference detection matches one engine detection with the same
    class id and name, box within box_tol px, score within score_tol. Returns an error list."""
    a, b = json.load(open(ref_json)), json.load(open(eng_json))
    errs = []
    if (a["width"], a["height"]) != (b["width"], b["height"]):
        errs.append(f"image size {b['width']}x{b['height']} != {a['width']}x{a['height']}")
    ra, rb = a["detections"], b["detections"]
    if len(ra) != len(rb):
        errs.append(f"{len(rb)} detections, reference has {len(ra)}")
    used = set()
    worst_box = worst_score = 0.0
    for i, r in enumerate(ra):
        best = None
        for j, e in enumerate(rb):
            if j in used or e["class_id"] != r["class_id"] or e["class_name"] != r["class_name"]:
                continue
            db = max(abs(x - y) for x, y in zip(e["box"], r["box"]))
            ds = abs(e["score"] - r["score"])
            if db <= box_tol and ds <= score_tol and (best is None or db + ds < best[1]):
                best = (j, db + ds, db, ds)
        if best is None:
            errs.append(f"reference detection {i} {r} has no match")
            continue
        used.add(best[0])
        worst_box, worst_score = max(worst_box, best[2]), max(worst_score, best[3])
    print(f"compare: {len(ra)} detections, max box diff {worst_box:.3g} px, max score diff {worst_score:.3g}")
    return errs


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    m = sub.add_parser("make")
    m.add_argument("--config", default="{}")
    m.add_argument("--seed", type=int, default=0)
    m.add_argument("--out", required=True)
    m.add_argument("--wrap", action="store_true")
    m.add_argument("--raw-out", help="also save the unwrapped state dict here")
    r = sub.add_parser("detect")
    r.add_argument("--pth", required=True)
    r.add_argument("--image", required=True)
    r.add_argument("--config", default="{}")
    r.add_argument("--thresh-out", help="also write the detections above the median score here")
    r.add_argument("--out", required=True)
    r.add_argument("--exif-rotate", action="store_true", help="apply a JPEG's EXIF Orientation tag")
    c = sub.add_parser("compare")
    c.add_argument("ref")
    c.add_argument("eng")
    c.add_argument("--box-tol", type=float, default=0.05)
    c.add_argument("--score-tol", type=float, default=1e-4)
    a = ap.parse_args()
    if a.cmd == "make":
        import torch
        sd = released_state_dict(json.loads(a.config), a.seed)
        torch.save({"model": sd, "epoch": 0} if a.wrap else sd, a.out)
        if a.raw_out:
            torch.save(sd, a.raw_out)
    elif a.cmd == "detect":
        ref_detect(a.pth, a.image, json.loads(a.config), a.out, a.thresh_out, a.exif_rotate)
    else:
        errs = compare(a.ref, a.eng, a.box_tol, a.score_tol)
        for e in errs[:10]:
            print("compare: " + e)
        raise SystemExit(1 if errs else 0)


if __name__ == "__main__":
    main()
