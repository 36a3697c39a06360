"""Golden-graph registry. Each area's module defines GRAPHS: dict name -> Graph; make_golden.py
collects them all. A Graph builds the reference module from a config, makes inputs for an input
shape and seed, and returns the named outputs (stages) the engine must reproduce."""
import importlib
from dataclasses import dataclass, field
from typing import Callable, Dict


@dataclass
class Graph:
    # config keys with their defaults (make_golden --list prints them); the config given on the
    # command line is merged over these.
    defaults: Dict
    # run(config, input_shape, seed) -> (weights: dict name->tensor, inputs: dict name->tensor,
    #                                    outputs: dict name->tensor)
    run: Callable
    # tolerance JSON (atol, rtol, nmse, optional per-output overrides under "outputs")
    tolerance: Dict = field(default_factory=lambda: {"atol": 1e-4, "rtol": 1e-4, "nmse": 1e-8})
    doc: str = ""
    # default input shape "N,C,H,W" when --input-shape is not given
    input_shape: str = "1,3,32,32"


_MODULES = ["layers", "attention", "dino", "bev", "bevgeom", "pro3d"]


def all_graphs():
    graphs = {}
    for m in _MODULES:
        try:
            mod = importlib.import_module(f"p3d_ref.graphs.{m}")
        except ModuleNotFoundError as e:
            if e.name == f"p3d_ref.graphs.{m}":
                continue
            raise
        for k, v in mod.GRAPHS.items():
            assert k not in graphs, f"graph {k} defined twice"
            graphs[k] = v
    return graphs
