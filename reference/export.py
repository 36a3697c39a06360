#!/usr/bin/python3
"""Converts a trained PyTorch checkpoint into the engine's weights file (safetensors layout, the
model config as JSON in the metadata key "config", the graph name in "graph").

  export.py --ckpt BEVHEIGHT.ckpt [--config JSON] --out W.safetensors   BEVHeight Lightning checkpoint
  export.py --dino DINO.pth       [--config JSON] --out W.safetensors   DINO state dict
  export.py --pro3d PRO3D.ckpt    [--config JSON] --out W.safetensors   Pro3D checkpoint or state dict
  --preprocess JSON adds the engine's preprocessing metadata (src_dim of the frames, ...);
  --label-export JSON the KITTI label export rules (score_threshold, class_map); --dtype F16 halves the file.
"""
import argparse
import json


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--ckpt", help="BEVHeight PyTorch-Lightning checkpoint (.ckpt)")
    g.add_argument("--dino", help="DINO state dict (.pth)")
    g.add_argument("--pro3d", help="Pro3D Lightning checkpoint or state dict (names of docs/pro3d.md)")
    ap.add_argument("--config", default="{}", help="JSON merged over the model's default config")
    ap.add_argument("--preprocess", help="JSON written as the 'preprocess' metadata (e.g. {\"src_dim\": [H, W]} "
                    "for frames that are not 1920x1080; reference/train.py writes RUN/preprocess.json)")
    ap.add_argument("--label-export", help="JSON written as the 'label_export' metadata of a 3D model, e.g. "
                    "{\"score_threshold\": 0.3} (the KITTI label cut, default 0.45; docs/pro3d.md)")
    ap.add_argument("--dtype", default="F32", choices=["F32", "F16"],
                    help="float storage: F16 halves the file; the engine computes in float32 either way")
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    try:
        cfg = json.loads(a.config)
    except json.JSONDecodeError as e:
        raise SystemExit(f"export: --config is not valid JSON: {e}")
    if not isinstance(cfg, dict):
        raise SystemExit("export: --config must be a JSON object")
    meta = {}
    if a.preprocess:
        try:
            pre = json.loads(a.preprocess)
        except json.JSONDecodeError as e:
            raise SystemExit(f"export: --preprocess is not valid JSON: {e}")
        if not isinstance(pre, dict):
            raise SystemExit("export: --preprocess must be a JSON object")
        meta["preprocess"] = json.dumps(pre, sort_keys=True)
    if a.label_export:
        try:
            le = json.loads(a.label_export)
        except json.JSONDecodeError as e:
            raise SystemExit(f"export: --label-export is not valid JSON: {e}")
        if not isinstance(le, dict) or a.dino:
            raise SystemExit("export: --label-export must be a JSON object, for a 3D model")
        meta["label_export"] = json.dumps(le, sort_keys=True)
    if a.ckpt:
        from p3d_ref import export_bev
        export_bev.export(a.ckpt, cfg, a.out, meta, a.dtype)
    elif a.pro3d:
        from p3d_ref import export_pro3d
        export_pro3d.export(a.pro3d, cfg, a.out, meta, a.dtype)
    else:
        from p3d_ref import export_dino
        export_dino.export(a.dino, cfg, a.out, a.dtype)
    print(a.out)


if __name__ == "__main__":
    main()
