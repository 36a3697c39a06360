#!/usr/bin/python3
"""Trains the 3D branch (BEVHeight or Pro3D) or the 2D detector (DINO, --config dino_tiny) on a
DAIR-V2X-I-layout folder (docs/training.md).

  PYTHONPATH=reference /usr/bin/python3 reference/train.py --data DIR --config pro3d_tiny --out RUN
      [--prior 'DIR/background/cam{camera:02d}_{tod}.png'] [--epochs N] [--batch B] [--resume RUN/last.pt]
      (--config bev_* --prior ...: BEVHeight w/ scene prior, the 6-channel stem of Pro3D)
  torchrun --nproc_per_node 2 reference/train.py ...          data-parallel (gloo on CPU, nccl on GPUs)

Writes RUN/log.jsonl (one line per step, one per epoch with validation AP), RUN/last.pt (resumable),
RUN/best.pt (best validation AP: 3D, or 2D for DINO), RUN/model_config.json and RUN/preprocess.json
(DINO: RUN/dino.pth) for reference/export.py.
Bad input: one line on stderr, exit status 2."""
import argparse
import json
import sys


def die(msg):
    print(msg, file=sys.stderr)
    sys.exit(2)


def parse(argv):
    from p3d_ref import train_models as tm
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, help="DAIR-V2X-I-layout folder (pro3d synth --out)")
    ap.add_argument("--config", default="pro3d_tiny", choices=sorted(tm.CONFIGS) + ["dino_tiny"], help="model config")
    ap.add_argument("--set", default="{}", help="JSON of model-config keys merged over --config")
    ap.add_argument("--grouping", choices=sorted(tm.GROUPINGS),
                    help="head tasks: function (Pro3D's default; bev: vehicles / two-wheelers / pedestrians+cones) "
                    "or appearance (bev's default: the released 6 tasks)")
    ap.add_argument("--fusion", choices=["joint", "per_prompt"], help="Pro3D fusion mode (default: the config's)")
    ap.add_argument("--no-prior", action="store_true", help="Pro3D without the scene prior (3-channel stem)")
    ap.add_argument("--prior", help="scene prior PNG path, {camera} = camera id, {tod} = day|night; a bev config "
                    "with it trains BEVHeight w/ scene prior (use_prior)")
    ap.add_argument("--prompts", help="folder of predicted 2D prompts NNNNNN.json (else jittered GT boxes)")
    ap.add_argument("--jitter", type=float, default=0.1, help="GT prompt jitter lambda (0 = exact GT boxes)")
    ap.add_argument("--no-aug", dest="aug", action="store_false", help="no virtual-camera augmentation")
    ap.add_argument("--out", required=True, help="run folder")
    ap.add_argument("--train-split", default="train")
    ap.add_argument("--val-split", default="val", help="'' = no validation")
    ap.add_argument("--val-every", type=int, default=1, help="validate every N epochs")
    ap.add_argument("--eval-cli", default="", help="the pro3d program (validation AP via `pro3d eval`)")
    ap.add_argument("--epochs", type=int, default=40)
    ap.add_argument("--max-steps", type=int, default=0, help="stop after this many optimiser steps (0 = all)")
    ap.add_argument("--batch", type=int, default=2, help="samples per process and micro-batch (>= 2)")
    ap.add_argument("--accum", type=int, default=1, help="micro-batches per optimiser step")
    ap.add_argument("--lr", type=float, help="AdamW lr (default 8e-4, the Pro3D paper's; DINO 1e-4, backbone / 10)")
    ap.add_argument("--lr-backbone", type=float, help="DINO: backbone lr (default lr / 10)")
    ap.add_argument("--train-backbone", action="store_true",
                    help="DINO: train the whole backbone, stem and layer1 too (default frozen, as for ImageNet weights)")
    ap.add_argument("--wd", type=float, help="weight decay (default 1e-7; DINO 1e-4)")
    ap.add_argument("--milestones", help="MultiStepLR epochs, gamma 0.1 (default 19,23; DINO: StepLR 11)")
    ap.add_argument("--clip", type=float, help="gradient-norm clip (default 5; DINO 0.1)")
    ap.add_argument("--heatmap-bias-init", type=float, default=None, help="e.g. -2.19 (default: none, parity)")
    ap.add_argument("--train-stem", action="store_true", help="train conv1 + bn1 (default frozen)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    ap.add_argument("--save-every", type=int, default=0, help="also checkpoint every N steps")
    ap.add_argument("--resume", help="checkpoint to resume from (RUN/last.pt)")
    ap.add_argument("--cache-mb", type=int, default=2048,
                    help="decoded frames kept in memory per split, MB (0 = none; never changes the results)")
    ap.add_argument("-q", "--quiet", action="store_true")
    a = ap.parse_args(argv)
    dino = a.config == "dino_tiny"
    for k, v3d, v2d in (("lr", 8e-4, 1e-4), ("wd", 1e-7, 1e-4), ("milestones", "19,23", "11"), ("clip", 5.0, 0.1)):
        if getattr(a, k) is None:
            setattr(a, k, v2d if dino else v3d)
    try:
        a.milestones = [int(x) for x in a.milestones.split(",") if x.strip()]
        over = json.loads(a.set)
        if not isinstance(over, dict):
            raise ValueError("--set must be a JSON object")
    except (ValueError, json.JSONDecodeError) as e:
        die(f"train: --set / --milestones: {e}")
    if a.batch < 2:
        die("train: --batch must be >= 2 (HeightNet's BatchNorm1d, training.md §4)")
    if a.cache_mb < 0:
        die("train: --cache-mb must be >= 0")
    if a.accum < 1 or a.epochs < 1:
        die("train: --accum and --epochs must be >= 1")
    if dino:
        from p3d_ref import train_dino
        try:
            return a, "dino", train_dino.make_config(over)
        except ValueError as e:
            die(f"train: config: {e}")
    if a.config.startswith("pro3d"):
        if a.fusion:
            over.setdefault("fusion_mode", a.fusion)
        if a.no_prior:
            over.setdefault("use_prior", False)
    else:
        if a.fusion or a.no_prior:
            die("train: --fusion and --no-prior are Pro3D options (a bev config has no prior unless --prior)")
        if a.prior:
            over.setdefault("use_prior", True)
    try:
        kind, cfg = tm.make_config(a.config, over, a.grouping)
    except ValueError as e:
        die(f"train: config: {e}")
    return a, kind, cfg


def main(argv=None):
    a, kind, cfg = parse(sys.argv[1:] if argv is None else argv)
    from p3d_ref import train_data as td
    from p3d_ref import train_loop
    try:
        if kind == "dino":
            from p3d_ref import train_dino_loop
            train_dino_loop.run(a, cfg)
        else:
            train_loop.run(a, kind, cfg)
    except td.DataError as e:
        print(f"train: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
