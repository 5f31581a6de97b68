"""``wta prep``: draw scenarios of a family on a map (or build given ones) and write a scenario set."""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys

from wta_jax.config import _f, params_from_args

PARAMS = True  # whether it takes --param NAME=VALUE (model constants)


@dataclasses.dataclass(frozen=True)
class Config:
    map: str | None = _f(None, "map: .shp, .geojson or a raster image; default the bundled Helsinki map")
    family: str = _f("s1", "scenario family (docs/model.md section 6)", ["s1", "s2", "s3", "s4", "s5"])
    count: int = _f(100, "number of scenarios", low=1)
    seed: int = _f(0, "random seed")
    out: str = _f("scenarios.npz", "output scenario set (.npz)")
    units: int | None = _f(None, "override the family's number of units", low=1)
    targets: int | None = _f(None, "override the family's number of targets", low=1)
    paths: int | None = _f(None, "override the family's paths per pair L", low=1)
    day: int | None = _f(None, "fix day (1) or night (0); default drawn per scenario", low=0, high=1)
    workers: int = _f(0, "worker processes (0: one per CPU core)", low=0)
    positions: str | None = _f(None, "JSON file of given scenarios instead of random draws")
    raster_res: float | None = _f(None, "metres per pixel of a raster map (default res_m)", above=0)
    block_size: int = _f(51, "adaptive-threshold block size for raster maps (odd)", low=3)
    offset: float = _f(10.0, "adaptive-threshold offset C for raster maps")


def run(cfg: Config, args: argparse.Namespace) -> int:
    import numpy as np

    from wta_jax.preprocessing.scenarios import (FAMILIES, build_scenario, generate_set, load_map, provenance,
                                         stack_scenarios, write_set)

    params = params_from_args(args)
    folder = os.path.dirname(os.path.abspath(cfg.out))
    if not os.path.isdir(folder):
        raise ValueError(f"cannot write {cfg.out}: folder {folder} does not exist")
    ctx = load_map(cfg.map, params.to_dict(), cfg.raster_res, cfg.block_size, cfg.offset)
    print(f"map {ctx.raster.name}: {ctx.raster.image.shape[1]}x{ctx.raster.image.shape[0]} px, "
          f"{ctx.graph.num_nodes} corners, {len(ctx.graph.edges)} edges "
          f"(raster {ctx.seconds['raster']:.2f} s, graph {ctx.seconds['graph']:.2f} s)", file=sys.stderr)
    if cfg.positions:
        with open(cfg.positions, encoding="utf-8") as fh:
            doc = json.load(fh)
        docs = doc if isinstance(doc, list) else [doc]
        num_paths = cfg.paths or FAMILIES[cfg.family].paths
        scens = [build_scenario(ctx, d["unit_type"], np.asarray(d["unit_pos"], float),
                                np.asarray(d["target_pos"], float), d["target_fp"], int(d.get("day", 1)),
                                num_paths, params.to_dict()) for d in docs]
        arrays = stack_scenarios(scens, num_paths)
        arrays.update(provenance(ctx, params.to_dict(), family="given", seed=None))
    else:
        workers = cfg.workers or os.cpu_count() or 1
        arrays = generate_set(ctx, cfg.family, cfg.count, cfg.seed, params.to_dict(), cfg.units, cfg.targets,
                              cfg.paths, cfg.day, workers=workers)
    write_set(cfg.out, arrays)
    s, n, k, l = arrays["path_valid"].shape
    print(f"wrote {cfg.out}: {s} scenarios, {n} units, {k} targets, {l} paths per pair "
          f"({arrays['path_valid'].mean():.1%} of path slots filled)")
    return 0
