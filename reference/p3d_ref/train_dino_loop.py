"""DINO training loop of reference/train.py --config dino_tiny: deterministic order and noise
(DN noise from a generator seeded by (seed, step, micro-batch)), AdamW 1e-4 / backbone 1e-5, wd
1e-4, clip 0.1, StepLR (lr drop at --milestones[0], gamma 0.1), DistributedDataParallel under
torchrun (gloo on CPU) with the sample layout of the 3D loop (rank r, micro-batch k of a step takes
the slice (r·accum + k)·batch of the step's global batch), resumable last.pt, a JSON-lines log
and a validation 2D AP per epoch through `pro3d eval` (best.pt). Step records carry `time`,
seconds since the start."""
import json
import os
import random
import subprocess
import time

import numpy as np
import torch
import torch.distributed as dist

from p3d_ref import dino as dn
from p3d_ref import train_data as td
from p3d_ref import train_dino as tdn
from p3d_ref import train_loop as tl

# the 2D moderate AP of KITTI R40 (Car 0.7, Pedestrian / Cyclist 0.5 IoU; the 2D IoUs are the same
# in the loose and strict sets)
VAL_KEYS = ["KITTI/Car_2D_moderate_loose", "KITTI/Pedestrian_2D_moderate_loose", "KITTI/Cyclist_2D_moderate_loose"]
SUPER_KITTI = {"vehicle": "Car", "cyclist": "Cyclist", "pedestrian": "Pedestrian"}


class TrainNet(torch.nn.Module):
    """forward(x, targets, gen) = the training forward + criterion (one module call per micro-batch
    for DDP)."""

    def __init__(self, model):
        super().__init__()
        self.model = model

    def forward(self, x, targets, gen):
        return tdn.criterion(tdn.forward_train(self.model, x, targets, gen), targets)


def kitti_type(name):
    """A detector class name -> the KITTI type `pro3d eval` merges (Car / Van / Truck / Bus -> Car,
    the cyclist classes -> Cyclist)."""
    return SUPER_KITTI.get(name, name[:1].upper() + name[1:])


def validate(model, cfg, frames, out_dir, eval_cli, data_root):
    """Reference model in eval mode + post_process (all num_select detections, no score cut: eval
    integrates over the scores) on every frame -> KITTI lines with the 2D box (3D columns are
    placeholders) in out_dir, scored by `pro3d eval --json`: mean 2D moderate AP of Car,
    Pedestrian, Cyclist (and the per-class values, COCO mAP), or (None, None) without the CLI."""
    os.makedirs(out_dir, exist_ok=True)
    model.eval()
    names = cfg["class_names"]
    with torch.no_grad():
        for f in frames:
            img = td.read_image(f["image"])
            H, W = img.shape[:2]
            logits, boxes = model(dn.preprocess(img, cfg))
            det = dn.post_process(logits, boxes, torch.tensor([[H, W]]), cfg["num_select"])[0]
            lines = []
            for r in det.tolist():
                x0, y0, x1, y1 = max(r[0], 0.0), max(r[1], 0.0), min(r[2], float(W)), min(r[3], float(H))
                if x1 > x0 and y1 > y0:
                    lines.append(f"{kitti_type(names[int(r[5])])} 0 0 0 {x0:.2f} {y0:.2f} {x1:.2f} {y1:.2f} "
                                 f"1 1 1 0 0 10 0 {r[4]:.6f}")
            with open(os.path.join(out_dir, f["id"] + ".txt"), "w") as fh:
                fh.write("".join(ln + "\n" for ln in lines))
    if not eval_cli:
        return None, None
    js = os.path.join(out_dir, "metrics.json")
    try:
        r = subprocess.run([eval_cli, "eval", "--gt", data_root, "--pred", out_dir, "--metric", "2d", "--json", js,
                            "-q"], capture_output=True, text=True)
    except OSError as e:
        raise td.DataError(f"{eval_cli}: cannot run the eval program ({e.strerror})") from None
    if r.returncode != 0:
        raise td.DataError(f"{eval_cli} eval failed: {(r.stderr or r.stdout).strip().splitlines()[-1:]}")
    with open(js) as fh:
        m = json.load(fh)
    per = {k: m[k] for k in VAL_KEYS + ["COCO/mAP"] if k in m}
    return float(np.mean([m[k] for k in VAL_KEYS])), per


def run(a, cfg):
    D = tl.Dist()
    torch.manual_seed(a.seed)
    np.random.seed(a.seed)
    random.seed(a.seed)
    torch.use_deterministic_algorithms(True)
    torch.set_num_threads(a.threads)
    tl.check_eval_cli(a.eval_cli)
    tset = tdn.DinoSet(a.data, a.train_split, cfg, a.aug, a.seed, getattr(a, "cache_mb", td.DEFAULT_CACHE_MB))
    G = a.batch * D.world * a.accum
    spe = len(tset) // G
    if spe == 0:
        raise td.DataError(f"{a.data}: split '{a.train_split}' has {len(tset)} frames, fewer than the global "
                           f"batch {G} (batch x ranks x accum)")
    vframes = tdn.DinoSet(a.data, a.val_split, cfg, False, a.seed).frames if a.val_split else None
    model = tdn.build(cfg, a.train_backbone)
    lr_bb = a.lr_backbone if a.lr_backbone is not None else a.lr / 10
    opt = torch.optim.AdamW(tdn.param_groups(model, a.lr, lr_bb), weight_decay=a.wd)
    sched = torch.optim.lr_scheduler.StepLR(opt, step_size=a.milestones[0] if a.milestones else 11, gamma=0.1)
    state = dict(epoch=0, step_in_epoch=0, step=0, best=None)
    if a.resume:
        ck = tl.load_ckpt(a.resume)
        if ck.get("kind") != "dino":
            raise td.DataError(f"{a.resume}: not a DINO checkpoint (kind '{ck.get('kind')}')")
        model.load_state_dict({k[len("model."):]: v for k, v in ck["state_dict"].items()})
        opt.load_state_dict(ck["optimizer"])
        sched.load_state_dict(ck["scheduler"])
        torch.set_rng_state(ck["rng"]["torch"])
        np.random.set_state(ck["rng"]["numpy"])
        random.setstate(ck["rng"]["python"])
        state = {k: ck[k] for k in state}
    params = [p for p in model.parameters() if p.requires_grad]
    net = TrainNet(model)
    if D.world > 1:
        net = torch.nn.parallel.DistributedDataParallel(net, find_unused_parameters=False)
    master = D.rank == 0
    os.makedirs(a.out, exist_ok=True)
    if master:
        with open(os.path.join(a.out, "model_config.json"), "w") as fh:
            json.dump(cfg, fh, sort_keys=True)
    log = open(os.path.join(a.out, "log.jsonl"), "a") if master else None
    bar = tl.Progress(not a.quiet and master)
    ckpt = os.path.join(a.out, "last.pt")
    max_steps = a.max_steps or spe * a.epochs
    argd = dict(vars(a))
    t_start, n_timed = time.time(), 0
    while state["epoch"] < a.epochs and state["step"] < max_steps:
        ep = state["epoch"]
        idx = tl.order(len(tset), a.seed, ep)
        sums, nsum = 0.0, 0
        while state["step_in_epoch"] < spe and state["step"] < max_steps:
            model.train()
            opt.zero_grad(set_to_none=True)
            base = state["step_in_epoch"] * G
            tot, parts = 0.0, {}
            for k in range(a.accum):
                micro = D.rank * a.accum + k  # global micro-batch index of this step
                lo = base + micro * a.batch
                gen = torch.Generator().manual_seed((a.seed * 1000003 + state["step"]) * 1024 + micro)
                x, targets = tdn.collate([tset.sample(i, ep) for i in idx[lo:lo + a.batch]])
                ctx = net.no_sync() if (D.world > 1 and k < a.accum - 1) else tl._null()
                with ctx:
                    loss, logs = net(x, targets, gen)
                    (loss / a.accum).backward()
                tot += float(loss) / a.accum
                for n, v in logs.items():
                    parts[n] = parts.get(n, 0.0) + v / a.accum
            gn = float(torch.nn.utils.clip_grad_norm_(params, a.clip))
            opt.step()
            names = sorted(parts)
            vals = D.mean([tot] + [parts[n] for n in names])  # mean over ranks = the global batch's
            tot, parts = vals[0], dict(zip(names, vals[1:]))
            if not np.isfinite(tot):
                raise td.DataError(f"step {state['step']}: loss is not finite ({tot})")
            state["step"] += 1
            state["step_in_epoch"] += 1
            n_timed += 1
            sums += tot
            nsum += 1
            if master:
                log.write(json.dumps(dict(step=state["step"], epoch=ep, loss=tot, grad_norm=gn,
                                          lr=opt.param_groups[0]["lr"], time=round(time.time() - t_start, 3),
                                          **parts)) + "\n")
                log.flush()
            bar.show(ep, a.epochs, state["step_in_epoch"], spe,
                     dict(loss=tot, ce=parts["ce"], bbox=parts["bbox"], giou=parts["giou"]))
            if a.save_every and state["step"] % a.save_every == 0 and master:
                tl.save_ckpt(ckpt, model, opt, sched, state, "dino", cfg, argd)
        if state["step_in_epoch"] >= spe:
            bar.end()
            state["epoch"] += 1
            state["step_in_epoch"] = 0
            sched.step()
            rec = dict(epoch=ep, train_loss=sums / nsum if nsum else None,
                       steps_per_s=n_timed / max(time.time() - t_start, 1e-9))
            if vframes is not None and master and (state["epoch"] % a.val_every == 0 or state["epoch"] == a.epochs):
                ap, per = validate(model, cfg, vframes, os.path.join(a.out, f"val_{state['epoch']:03d}"),
                                   a.eval_cli, a.data)
                rec.update(val_ap=ap, val=per)
                if ap is not None and (state["best"] is None or ap > state["best"]):
                    state["best"] = ap
                    tl.save_ckpt(os.path.join(a.out, "best.pt"), model, opt, sched, state, "dino", cfg, argd)
            if master:
                log.write(json.dumps(rec) + "\n")
                log.flush()
                tl.save_ckpt(ckpt, model, opt, sched, state, "dino", cfg, argd)
    if master:
        tl.save_ckpt(ckpt, model, opt, sched, state, "dino", cfg, argd)
        torch.save({"model": model.state_dict()}, os.path.join(a.out, "dino.pth"))  # export.py --dino
        log.close()
    bar.end()
    D.barrier()
    if D.world > 1:
        dist.destroy_process_group()
    return state
