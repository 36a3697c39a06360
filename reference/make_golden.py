#!/usr/bin/python3
"""Writes a self-describing golden file for any graph and configuration.

  make_golden.py --graph NAME [--config JSON] [--input-shape N,C,H,W] [--seed S] --out FILE
  make_golden.py --list
  make_golden.py --bundled [--out-dir DIR]    (re-writes every golden listed in tests/golden/manifest.json)

The file (safetensors layout) holds the graph's weights under their state-dict names, the inputs
under "in/<name>", the expected outputs under "out/<name>", and metadata keys graph, config,
input_shape, seed, tolerance."""
import argparse
import json
import os

import torch

from p3d_ref import st
from p3d_ref.graphs import all_graphs

HERE = os.path.dirname(os.path.abspath(__file__))
MANIFEST = os.path.join(HERE, "..", "tests", "golden", "manifest.json")


def parse_shape(s):
    try:
        dims = [int(v) for v in s.split(",")]
    except ValueError:
        raise SystemExit(f"make_golden: --input-shape '{s}' is not a comma-separated list of integers")
    if not dims or any(d <= 0 for d in dims):
        raise SystemExit(f"make_golden: --input-shape '{s}' must have positive dims")
    return dims


def make(graph_name, config, input_shape, seed, out):
    graphs = all_graphs()
    if graph_name not in graphs:
        raise SystemExit(f"make_golden: unknown graph '{graph_name}' (see --list)")
    g = graphs[graph_name]
    unknown = set(config) - set(g.defaults)
    if unknown:
        raise SystemExit(f"make_golden: graph '{graph_name}' has no config key(s) {sorted(unknown)}; "
                         f"keys: {sorted(g.defaults)}")
    cfg = dict(g.defaults)
    cfg.update(config)
    shape = parse_shape(input_shape or g.input_shape)
    torch.manual_seed(seed)
    torch.set_num_threads(1)
    with torch.no_grad():
        weights, inputs, outputs = g.run(cfg, shape, seed)
    tensors = dict(weights)
    for k, v in inputs.items():
        tensors["in/" + k] = v
    for k, v in outputs.items():
        tensors["out/" + k] = v
    meta = {"graph": graph_name, "config": json.dumps(cfg, sort_keys=True),
            "input_shape": ",".join(map(str, shape)), "seed": str(seed),
            "tolerance": json.dumps(g.tolerance, sort_keys=True)}
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    st.save(out, tensors, meta)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--graph")
    ap.add_argument("--config", default="{}", help="JSON object merged over the graph's defaults")
    ap.add_argument("--input-shape", default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out")
    ap.add_argument("--list", action="store_true", help="print graph names and their config keys")
    ap.add_argument("--bundled", action="store_true", help="re-write all goldens of tests/golden/manifest.json")
    ap.add_argument("--out-dir", default=os.path.join(HERE, "..", "tests", "golden"))
    ap.add_argument("--only", default=None, help="with --bundled: only entries whose file contains this")
    a = ap.parse_args()
    if a.list:
        for name, g in sorted(all_graphs().items()):
            print(f"{name}: input_shape {g.input_shape}; config {json.dumps(g.defaults, sort_keys=True)}"
                  + (f"\n    {g.doc}" if g.doc else ""))
        return
    if a.bundled:
        with open(MANIFEST) as f:
            entries = json.load(f)["goldens"]
        for e in entries:
            if a.only and a.only not in e["file"]:
                continue
            out = os.path.join(a.out_dir, e["file"])
            make(e["graph"], e.get("config", {}), e.get("input_shape"), e.get("seed", 0), out)
            print(out)
        return
    if not a.graph or not a.out:
        ap.error("--graph and --out are required (or --list / --bundled)")
    try:
        config = json.loads(a.config)
    except json.JSONDecodeError as e:
        raise SystemExit(f"make_golden: --config is not valid JSON: {e}")
    if not isinstance(config, dict):
        raise SystemExit("make_golden: --config must be a JSON object")
    print(make(a.graph, config, a.input_shape, a.seed, a.out))


if __name__ == "__main__":
    main()
