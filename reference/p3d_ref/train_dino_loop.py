"""DINO training loop of reference/train.py --config dino_tiny: deterministic order and noise
(DN noise from a generator seeded by (seed, step)), AdamW 1e-4 / backbone 1e-5, wd 1e-4,
clip 0.1, StepLR (lr drop at --milestones[0], gamma 0.1), resumable last.pt, JSON-lines log.
One process (no DDP for DINO yet). Step records carry `time`, seconds since the start."""
import json
import os
import random
import time

import numpy as np
import torch

from p3d_ref import train_data as td
from p3d_ref import train_dino as tdn
from p3d_ref import train_loop as tl


def run(a, cfg):
    torch.manual_seed(a.seed)
    np.random.seed(a.seed)
    random.seed(a.seed)
    torch.use_deterministic_algorithms(True)
    torch.set_num_threads(a.threads)
    tset = tdn.DinoSet(a.data, a.train_split, cfg, a.aug, a.seed)
    spe = len(tset) // (a.batch * a.accum)
    if spe == 0:
        raise td.DataError(f"{a.data}: split '{a.train_split}' has {len(tset)} frames, fewer than the batch")
    model = tdn.build(cfg, a.train_backbone)
    lr_bb = a.lr_backbone if a.lr_backbone is not None else a.lr / 10
    opt = torch.optim.AdamW(tdn.param_groups(model, a.lr, lr_bb), weight_decay=a.wd)
    sched = torch.optim.lr_scheduler.StepLR(opt, step_size=a.milestones[0] if a.milestones else 11, gamma=0.1)
    state = dict(epoch=0, step_in_epoch=0, step=0, best=None)
    if a.resume:
        ck = tl.load_ckpt(a.resume)
        model.load_state_dict({k[len("model."):]: v for k, v in ck["state_dict"].items()})
        opt.load_state_dict(ck["optimizer"])
        sched.load_state_dict(ck["scheduler"])
        torch.set_rng_state(ck["rng"]["torch"])
        state = {k: ck[k] for k in state}
    params = [p for p in model.parameters() if p.requires_grad]
    os.makedirs(a.out, exist_ok=True)
    with open(os.path.join(a.out, "model_config.json"), "w") as fh:
        json.dump(cfg, fh, sort_keys=True)
    log = open(os.path.join(a.out, "log.jsonl"), "a")
    bar = tl.Progress(not a.quiet)
    ckpt = os.path.join(a.out, "last.pt")
    max_steps = a.max_steps or spe * a.epochs
    argd = dict(vars(a))
    t_start = time.time()
    while state["epoch"] < a.epochs and state["step"] < max_steps:
        ep = state["epoch"]
        idx = tl.order(len(tset), a.seed, ep)
        while state["step_in_epoch"] < spe and state["step"] < max_steps:
            model.train()
            opt.zero_grad(set_to_none=True)
            base = state["step_in_epoch"] * a.batch * a.accum
            tot, parts = 0.0, {}
            for k in range(a.accum):
                gen = torch.Generator().manual_seed((a.seed * 1000003 + state["step"]) * 1024 + k)
                x, targets = tdn.collate([tset.sample(i, ep) for i in idx[base + k * a.batch:base + (k + 1) * a.batch]])
                loss, logs = tdn.criterion(tdn.forward_train(model, x, targets, gen), targets)
                (loss / a.accum).backward()
                tot += float(loss) / a.accum
                for n, v in logs.items():
                    parts[n] = parts.get(n, 0.0) + v / a.accum
            gn = float(torch.nn.utils.clip_grad_norm_(params, a.clip))
            opt.step()
            if not np.isfinite(tot):
                raise td.DataError(f"step {state['step']}: loss is not finite ({tot})")
            state["step"] += 1
            state["step_in_epoch"] += 1
            log.write(json.dumps(dict(step=state["step"], epoch=ep, loss=tot, grad_norm=gn,
                                      lr=opt.param_groups[0]["lr"], time=round(time.time() - t_start, 3), **parts)) + "\n")
            log.flush()
            bar.show(ep, a.epochs, state["step_in_epoch"], spe,
                     dict(loss=tot, ce=parts["ce"], bbox=parts["bbox"], giou=parts["giou"]))
            if a.save_every and state["step"] % a.save_every == 0:
                tl.save_ckpt(ckpt, model, opt, sched, state, "dino", cfg, argd)
        if state["step_in_epoch"] >= spe:
            bar.end()
            state["epoch"] += 1
            state["step_in_epoch"] = 0
            sched.step()
            tl.save_ckpt(ckpt, model, opt, sched, state, "dino", cfg, argd)
    tl.save_ckpt(ckpt, model, opt, sched, state, "dino", cfg, argd)
    torch.save({"model": model.state_dict()}, os.path.join(a.out, "dino.pth"))  # export.py --dino
    log.close()
    bar.end()
    return state
