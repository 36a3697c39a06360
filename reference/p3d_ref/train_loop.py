"""The 3D-branch training loop of reference/train.py: deterministic sample order, gradient
accumulation, DistributedDataParallel (torchrun), AdamW + MultiStepLR + clip 5 (training.md §4,
§6.1), checkpoints that resume exactly (model, optimiser, scheduler, RNG, epoch / step), a JSON-lines
log, a progress bar, validation through `pro3d eval` and the best checkpoint by validation AP."""
import json
import os
import random
import subprocess
import sys
import time

import numpy as np
import torch
import torch.distributed as dist

from p3d_ref import bev_geom
from p3d_ref import bev_model as bm
from p3d_ref import train_data as td
from p3d_ref import train_models as tm
from p3d_ref import train_targets as tt

VAL_KEYS = ["KITTI/Car_3D_moderate_loose", "KITTI/Pedestrian_3D_moderate_loose", "KITTI/Cyclist_3D_moderate_loose"]


class Dist:
    """Rank / world from torchrun's environment; gloo on CPU, nccl with CUDA."""

    def __init__(self):
        self.world = int(os.environ.get("WORLD_SIZE", "1"))
        self.rank = int(os.environ.get("RANK", "0"))
        if self.world > 1:
            dist.init_process_group("nccl" if torch.cuda.is_available() else "gloo")

    def mean(self, values):
        t = torch.tensor(values, dtype=torch.float64)
        if self.world > 1:
            dist.all_reduce(t)
            t /= self.world
        return t.tolist()

    def barrier(self):
        if self.world > 1:
            dist.barrier()


def order(n, seed, epoch):
    """Sample order of an epoch (shuffled, [D]; upstream's single-GPU loader does not shuffle)."""
    g = torch.Generator().manual_seed(seed * 1000003 + epoch)
    return torch.randperm(n, generator=g).tolist()


def save_ckpt(path, model, opt, sched, state, kind, cfg, args):
    sd = {"model." + k: v for k, v in model.state_dict().items()}
    ck = dict(state_dict=sd, optimizer=opt.state_dict(), scheduler=sched.state_dict(), kind=kind, config=cfg,
              args=args, rng=dict(torch=torch.get_rng_state(), numpy=np.random.get_state(), python=random.getstate()),
              **state)
    tmp = path + ".tmp"
    torch.save(ck, tmp)
    os.replace(tmp, path)


def load_ckpt(path):
    try:
        return torch.load(path, map_location="cpu")
    except FileNotFoundError:
        raise td.DataError(f"{path}: checkpoint not found") from None
    except Exception as e:  # noqa: BLE001 - torch raises many types for a bad file
        raise td.DataError(f"{path}: not a checkpoint ({type(e).__name__})") from None


class Progress:
    def __init__(self, enabled):
        self.enabled = enabled and sys.stderr.isatty()
        self.t0 = time.time()

    def show(self, epoch, epochs, i, n, logs):
        if not self.enabled:
            return
        w = 24
        k = int(w * i / max(n, 1))
        txt = " ".join(f"{a} {b:.4g}" for a, b in logs.items())
        sys.stderr.write(f"\repoch {epoch + 1}/{epochs} [{'#' * k}{'.' * (w - k)}] {i}/{n} {txt}  ")
        sys.stderr.flush()

    def end(self):
        if self.enabled:
            sys.stderr.write("\n")


def check_eval_cli(path):
    """--eval-cli must name an executable file (checked before training, not at the first validation)."""
    if path and not (os.path.isfile(path) and os.access(path, os.X_OK)):
        raise td.DataError(f"{path}: --eval-cli is not an executable file")


def validate(model, kind, cfg, vset, out_dir, eval_cli, data_root):
    """Reference model + decode on every val frame -> KITTI lines in out_dir, scored by
    `pro3d eval` (KITTI R40, BEVHeight's DAIR-V2X-I protocol): mean 3D moderate AP (loose) of Car,
    Pedestrian, Cyclist, or None without the CLI."""
    os.makedirs(out_dir, exist_ok=True)
    model.eval()
    names, kmap = tm.head_names(kind, cfg), tm.kitti_map(kind, cfg)
    dcfg = bm.decode_cfg(cfg)
    with torch.no_grad():
        for i in range(len(vset)):
            s = vset.sample(i, 0)
            f = vset.frames[s["frame"]]
            b = td.collate([s])
            if kind == "bev":
                img, prior = tm.split_prior(cfg, b["img"])
                boxes, scores, labels = bev_geom.get_bboxes(model(img, b["mats"], prior=prior), dcfg)[0]
            else:
                prior = b["img"][:, 3:] if cfg["use_prior"] else None
                r = model(b["img"][:, :3], prior, b["mats"], s["prompts"], s["prompt_classes"])
                boxes, scores, labels = r["boxes"], r["scores"], r["labels"]
            lines = bev_geom.kitti_lines(boxes.double().numpy(), scores.numpy(), labels.numpy(), f["K"], f["T"],
                                         (vset.src_hw[1], vset.src_hw[0]), class_names=names, class_map=kmap)
            with open(os.path.join(out_dir, f["id"] + ".txt"), "w") as fh:
                fh.write("".join(ln + "\n" for ln in lines))
    if not eval_cli:
        return None, None
    js = os.path.join(out_dir, "metrics.json")
    try:
        r = subprocess.run([eval_cli, "eval", "--gt", data_root, "--pred", out_dir, "--json", js, "-q"],
                           capture_output=True, text=True)
    except OSError as e:
        raise td.DataError(f"{eval_cli}: cannot run the eval program ({e.strerror})") from None
    if r.returncode != 0:
        raise td.DataError(f"{eval_cli} eval failed: {(r.stderr or r.stdout).strip().splitlines()[-1:]}")
    with open(js) as fh:
        m = json.load(fh)
    return float(np.mean([m[k] for k in VAL_KEYS])), {k: m[k] for k in VAL_KEYS}


def run(a, kind, cfg):
    """a: argparse namespace of train.py."""
    D = Dist()
    torch.manual_seed(a.seed)
    np.random.seed(a.seed)
    random.seed(a.seed)
    torch.use_deterministic_algorithms(True)
    torch.set_num_threads(a.threads)
    check_eval_cli(a.eval_cli)
    opts = dict(aug=a.aug, jitter=a.jitter, prior=a.prior, prompts_dir=a.prompts, seed=a.seed, score_thr=0.3,
                cache_mb=getattr(a, "cache_mb", td.DEFAULT_CACHE_MB))
    names, cmap = tm.head_names(kind, cfg), tm.class_map(kind, cfg)
    tset = td.TrainSet(a.data, a.train_split, cfg, kind, cmap, names, opts)
    G = a.batch * D.world * a.accum
    steps_per_epoch = len(tset) // G
    if steps_per_epoch == 0:
        raise td.DataError(f"{a.data}: split '{a.train_split}' has {len(tset)} samples, fewer than the global "
                           f"batch {G} (batch x ranks x accum)")
    vset = None
    if a.val_split:
        vcfg = dict(cfg, fusion_mode="joint") if kind == "pro3d" else cfg
        vset = td.TrainSet(a.data, a.val_split, vcfg, kind, cmap, names, dict(opts, aug=False, jitter=0.0))
    model = tm.build(kind, cfg)
    if a.heatmap_bias_init is not None:
        tm.set_heatmap_bias_(model, a.heatmap_bias_init)
    frozen = not a.train_stem
    if frozen:
        tm.freeze_stem_(model)
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=a.lr, weight_decay=a.wd)
    sched = torch.optim.lr_scheduler.MultiStepLR(opt, milestones=a.milestones, gamma=0.1)
    state = dict(epoch=0, step_in_epoch=0, step=0, best=None)
    if a.resume:
        ck = load_ckpt(a.resume)
        model.load_state_dict({k[len("model."):]: v for k, v in ck["state_dict"].items()})
        opt.load_state_dict(ck["optimizer"])
        sched.load_state_dict(ck["scheduler"])
        torch.set_rng_state(ck["rng"]["torch"])
        np.random.set_state(ck["rng"]["numpy"])
        random.setstate(ck["rng"]["python"])
        state = {k: ck[k] for k in state}
    net = TrainNet(model, kind)
    if D.world > 1:
        net = torch.nn.parallel.DistributedDataParallel(net, find_unused_parameters=False)
    master = D.rank == 0
    os.makedirs(a.out, exist_ok=True)
    log = open(os.path.join(a.out, "log.jsonl"), "a") if master else None
    if master:
        with open(os.path.join(a.out, "model_config.json"), "w") as fh:
            # every key given, so the preset only names the model family for export.py --config
            json.dump(dict(cfg, preset="r101_256x256" if kind == "bev" else "pro3d_r101"), fh, sort_keys=True)
        with open(os.path.join(a.out, "preprocess.json"), "w") as fh:
            json.dump({"src_dim": list(tset.src_hw)}, fh)
    bar = Progress(not a.quiet and master)
    argd = {k: v for k, v in vars(a).items()}
    ckpt = os.path.join(a.out, "last.pt")
    max_steps = a.max_steps or steps_per_epoch * a.epochs
    t_start, n_timed = time.time(), 0
    while state["epoch"] < a.epochs and state["step"] < max_steps:
        ep = state["epoch"]
        idx = order(len(tset), a.seed, ep)
        sums, nsum = np.zeros(3), 0
        while state["step_in_epoch"] < steps_per_epoch and state["step"] < max_steps:
            tm.train_mode_(model, frozen)
            base = state["step_in_epoch"] * G
            opt.zero_grad(set_to_none=True)
            parts = np.zeros(3)
            for k in range(a.accum):
                micro = D.rank * a.accum + k  # global micro-batch index of this step
                lo = base + micro * a.batch
                # dropout draws from a seed of (seed, step, micro-batch): the same for any split of
                # the global batch over ranks / accumulation, and after a resume
                torch.manual_seed((a.seed * 1000003 + state["step"]) * 1024 + micro)
                batch = td.collate([tset.sample(i, ep) for i in idx[lo:lo + a.batch]])
                targets = tt.batch_targets(batch["gt_boxes"], batch["gt_labels"], cfg)
                ctx = net.no_sync() if (D.world > 1 and k < a.accum - 1) else _null()
                with ctx:
                    loss, p = tt.detection_loss(net(batch), targets)
                    (loss / a.accum).backward()
                parts += np.array([float(loss), p["hm"], p["bbox"]]) / a.accum
            gn = float(torch.nn.utils.clip_grad_norm_(params, a.clip))
            opt.step()
            parts = np.array(D.mean(list(parts)))
            if not np.isfinite(parts).all():
                raise td.DataError(f"step {state['step']}: loss is not finite ({parts[0]})")
            state["step"] += 1
            state["step_in_epoch"] += 1
            n_timed += 1
            sums += parts
            nsum += 1
            rec = dict(step=state["step"], epoch=ep, loss=parts[0], hm=parts[1], bbox=parts[2], grad_norm=gn,
                       lr=opt.param_groups[0]["lr"], time=round(time.time() - t_start, 3))
            if master:
                log.write(json.dumps(rec) + "\n")
                log.flush()
            bar.show(ep, a.epochs, state["step_in_epoch"], steps_per_epoch,
                     dict(loss=parts[0], hm=parts[1], bbox=parts[2]))
            if a.save_every and state["step"] % a.save_every == 0 and master:
                save_ckpt(ckpt, model, opt, sched, state, kind, cfg, argd)
        if state["step_in_epoch"] >= steps_per_epoch:
            bar.end()
            state["epoch"] += 1
            state["step_in_epoch"] = 0
            sched.step()
            rec = dict(epoch=ep, train_loss=float(sums[0] / max(nsum, 1)) if nsum else None,
                       steps_per_s=n_timed / max(time.time() - t_start, 1e-9))
            if vset is not None and master and (state["epoch"] % a.val_every == 0 or state["epoch"] == a.epochs):
                ap, per = validate(model, kind, cfg, vset, os.path.join(a.out, f"val_{state['epoch']:03d}"),
                                   a.eval_cli, a.data)
                rec.update(val_ap=ap, val=per)
                if ap is not None and (state["best"] is None or ap > state["best"]):
                    state["best"] = ap
                    save_ckpt(os.path.join(a.out, "best.pt"), model, opt, sched, state, kind, cfg, argd)
            if master:
                log.write(json.dumps(rec) + "\n")
                log.flush()
                save_ckpt(ckpt, model, opt, sched, state, kind, cfg, argd)
    if master:
        save_ckpt(ckpt, model, opt, sched, state, kind, cfg, argd)
        log.close()
    bar.end()
    D.barrier()
    if D.world > 1:
        dist.destroy_process_group()
    return state


class TrainNet(torch.nn.Module):
    """forward(batch) = the training forward (so DDP sees one module call per micro-batch)."""

    def __init__(self, model, kind):
        super().__init__()
        self.model, self.kind = model, kind

    def forward(self, batch):
        return tm.forward_train(self.model, self.kind, batch)


class _null:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False
