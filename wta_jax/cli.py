"""The ``wta`` command: ``prep``, ``render``, ``eval``, ``solve``, ``train``, ``plan``, ``bench``.

Each subcommand's options come from a frozen config dataclass (see :mod:`wta_jax.config`). Errors in the
user's input end the command with ``error: <what is wrong>`` and exit status 2, never a traceback.
"""
from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
import os
import sys
from typing import Callable

from wta_jax.compile_cache import enable_compile_cache
from wta_jax.config import (_f, add_config_args, add_param_args, add_union_config_args, config_from_args,
                            params_from_args)


@dataclasses.dataclass(frozen=True)
class PrepConfig:
    map: str | None = _f(None, "map: .shp, .geojson or a raster image; default the bundled Helsinki map")
    family: str = _f("s1", "scenario family (MODEL.md section 6)", ["s1", "s2", "s3", "s4", "s5"])
    count: int = _f(100, "number of scenarios")
    seed: int = _f(0, "random seed")
    out: str = _f("scenarios.npz", "output scenario set (.npz)")
    units: int | None = _f(None, "override the family's number of units")
    targets: int | None = _f(None, "override the family's number of targets")
    paths: int | None = _f(None, "override the family's paths per pair L")
    day: int | None = _f(None, "fix day (1) or night (0); default drawn per scenario")
    workers: int = _f(0, "worker processes (0: one per CPU core)")
    positions: str | None = _f(None, "JSON file of given scenarios instead of random draws")
    raster_res: float | None = _f(None, "metres per pixel of a raster map (default res_m)")
    block_size: int = _f(51, "adaptive-threshold block size for raster maps (odd)")
    offset: float = _f(10.0, "adaptive-threshold offset C for raster maps")


@dataclasses.dataclass(frozen=True)
class RenderConfig:
    set: str = _f("scenarios.npz", "scenario set (.npz)")
    index: int = _f(0, "scenario index in the set")
    plans: str | None = _f(None, "plan file (JSON) to draw")
    out: str = _f("scenario.png", "output PNG")
    candidates: bool = _f(True, "draw every candidate path faintly")


def cmd_prep(cfg: PrepConfig, args: argparse.Namespace) -> int:
    import numpy as np

    from preprocessing.scenarios import (FAMILIES, build_scenario, generate_set, load_map, provenance,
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


def cmd_render(cfg: RenderConfig, args: argparse.Namespace) -> int:
    from wta_jax.io import load_plans, load_set, plans_to_arrays
    from wta_jax.render import render_scenario

    data = load_set(cfg.set)
    plan = None
    if cfg.plans:
        plans = load_plans(cfg.plans)
        plans_to_arrays(plans, data)  # validates every plan against the set
        plan = plans[cfg.index]
    render_scenario(data, cfg.index, cfg.out, plan=plan, candidates=cfg.candidates)
    print(f"wrote {cfg.out}")
    return 0


COMMANDS: dict[str, tuple[type, Callable[..., int], str, bool]] = {
    "prep": (PrepConfig, cmd_prep, "draw scenarios on a map and compute their path tensors", True),
    "render": (RenderConfig, cmd_render, "draw a scenario (and a plan) as a PNG", False),
}


def _register_later_commands() -> None:
    """Commands whose modules need JAX are registered here, so ``wta prep`` never imports JAX."""
    importlib.import_module("wta_jax.commands")  # adds eval, solve, train, plan, bench to COMMANDS


def build_parser() -> argparse.ArgumentParser:
    _register_later_commands()
    parser = argparse.ArgumentParser(prog="wta", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (cls, _, helptext, with_params) in COMMANDS.items():
        p = sub.add_parser(name, help=helptext, description=helptext)
        add_config_args(p, cls)
        for extra in getattr(cls, "extra_configs", ()):
            add_config_args(p, extra)
        if getattr(cls, "union_configs", ()):
            add_union_config_args(p, cls.union_configs)
        if with_params:
            add_param_args(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    enable_compile_cache()  # wta_jax.compile_cache: programs compiled once on this machine are loaded later
    cls, fn, _, _ = COMMANDS[args.command]
    try:
        return fn(config_from_args(cls, args), args)
    except (ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    # `python -m wta_jax.cli`: run the imported module's main, whose COMMANDS the later commands register into
    # (this file, run as __main__, is a second copy of the module).
    from wta_jax.cli import main as _main

    sys.exit(_main())
