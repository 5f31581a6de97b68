"""``wta sweep``: train a grid of training options times seeds as one compiled program, and score every cell.

    wta sweep --grid lr-start=3e-4,1e-3 --grid ent-start=0.01,0.02 --seeds 3 --env-steps 573440 --out sweep

Every ``wta train`` option is an option here too (the grid's base values); ``--grid NAME=V1,V2,...`` sweeps a
numeric one (repeatable; the cells are every combination). See :mod:`wta_jax.training.sweep` for which options
share one program and what the summary holds.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os

from wta_jax.cli.train import RunConfig, algo_config, training_sets
from wta_jax.config import _f
from wta_jax.io import atomic_write_text

PARAMS = False  # whether it takes --param NAME=VALUE (model constants)


@dataclasses.dataclass(frozen=True)
class Config(RunConfig):
    grid: tuple[str, ...] = _f((), "NAME=V1,V2,...: a numeric training option and the values it takes (repeatable; "
                                   "the cells are every combination of the values)", repeat=True)
    seeds: int = _f(3, "training seeds of every cell, vmapped in the same program", low=1)
    out: str = _f("checkpoints/sweep", "sweep folder: a folder per cell, summary.csv, summary.png")
    validation: str | None = _f(None, "validation set whose scenarios every cell's seeds plan greedily, scored "
                                      "by the gap to the exact optimum (default: --validation-count scenarios "
                                      "prepared like the first family's set at seed --set-seed + 100003)")
    validation_count: int = _f(64, "scenarios of the prepared validation set (0: no validation scores)", low=0)


def run(cfg: Config, args: argparse.Namespace) -> int:
    from wta_jax.training import sweep

    base = algo_config(args)
    grid = sweep.parse_grid(type(base), cfg.grid)
    all_cells = sweep.cells(grid)
    configs = [dataclasses.replace(base, **cell) for cell in all_cells]  # each cell's options checked, no work yet
    set_paths, record, validation = training_sets(cfg, 0 if cfg.validation else cfg.validation_count)
    validation = cfg.validation or validation

    from wta_jax.training.driver import checkpoint_steps, read_metrics, traceable, train_run, versions
    from wta_jax.training.pipeline import training_inputs

    # The cell with the most imitation asks for the exact plans where any cell imitates.
    needs = max(configs, key=lambda c: getattr(c, "imitation_coef", 0.0))
    params, env_data, inputs, init_params = training_inputs(needs, set_paths, cfg.optima, cfg.init)
    record.update(inputs)
    folders = [os.path.join(cfg.out, sweep.cell_name(i, c)) for i, c in enumerate(all_cells)]
    trained = [os.path.exists(os.path.join(f, "params.msgpack")) for f in folders]
    for folder, config, done in zip(folders, configs, trained):  # what an earlier call left, before any tracing
        if done:
            sweep.check_trained(folder, config, cfg.seeds, cfg.seed, env_data, cfg.chunk)
    traced = tuple(n for n in grid if isinstance(getattr(base, n), float))
    plan_path = os.path.join(cfg.out, "sweep.json")
    if all(trained) and os.path.exists(plan_path):  # nothing to train: the programs as they were made
        with open(plan_path, encoding="utf-8") as fh:
            traced = tuple(json.load(fh)["traced"])
    elif not all(trained):
        traced = traceable(base, params, env_data, traced)
    while not all(trained):  # the floats every group's program can take as inputs (its values may add branches)
        groups = sweep.programs_of(all_cells, traced)
        kept = set(traced)
        for static, _ in groups:
            if static:
                kept &= set(traceable(dataclasses.replace(base, **static), params, env_data, traced))
        if kept == set(traced):
            break
        traced = tuple(n for n in traced if n in kept)
    groups = sweep.programs_of(all_cells, traced)
    os.makedirs(cfg.out, exist_ok=True)
    plan = {"algo": base.algo, "grid": {k: list(v) for k, v in grid.items()}, "traced": list(traced),
            "programs": [{"static": s, "cells": idx} for s, idx in groups], "seeds": cfg.seeds, "seed": cfg.seed,
            "base_config": dataclasses.asdict(base), "cells": [os.path.basename(f) for f in folders],
            "validation": os.path.abspath(validation) if validation else None, "versions": versions()}
    atomic_write_text(plan_path, json.dumps(plan, indent=2) + "\n")
    print(f"sweep: {len(all_cells)} cells x {cfg.seeds} seeds in {len(groups)} program(s); traced: "
          f"{', '.join(traced) or 'none'}", flush=True)
    for g, (static, index) in enumerate(groups):
        cell_folders = tuple(folders[i] for i in index)
        if all(trained[i] for i in index):
            print(f"program {g}: cells {index} already trained", flush=True)
            continue
        out = os.path.join(cfg.out, f"program{g}") if traced else cell_folders[0]
        resume = bool(checkpoint_steps(os.path.join(out, "ckpt")))
        if resume and not cfg.resume:
            raise ValueError(f"{out} holds a checkpoint of an unfinished sweep: --resume goes on with it")
        cells = {n: tuple(all_cells[i][n] for i in index) for n in traced} or None
        print(f"program {g}: cells {index}{' (' + ', '.join(f'{k}={v:g}' for k, v in static.items()) + ')' if static else ''}",
              flush=True)
        train_run(dataclasses.replace(base, **static), params, env_data, out, seeds=cfg.seeds, seed=cfg.seed,
                  chunk=cfg.chunk, resume=resume, record={**record, "sweep": os.path.abspath(cfg.out)},
                  init_params=init_params, cells=cells, cell_folders=cell_folders if cells else ())
    figures = []
    scored = None
    if validation:
        from wta_jax.env import make_env_data
        from wta_jax.io import load_set, set_params
        from wta_jax.model import scenarios_from_set
        from wta_jax.solvers import solve

        vdata = load_set(validation)
        vp = set_params(vdata)
        venv = make_env_data(scenarios_from_set(vdata), vp)
        scored = (vp, venv, solve("exact", vp, venv))
    for folder in folders:
        with open(os.path.join(folder, "config.json"), encoding="utf-8") as fh:
            recorded = json.load(fh)
        diverged = {int(k) for k in recorded.get("diverged", {})}
        fig = sweep.final_figures(read_metrics(os.path.join(folder, "metrics.csv")),
                                  int(recorded["train_config"]["updates"]), cfg.seeds, diverged)
        if scored:
            fig.update(sweep.validation_figures(folder, cfg.seeds, *scored, diverged))
        figures.append(fig)
    rows = sweep.summary_rows(grid, all_cells, folders, figures)
    csv_path, png_path = sweep.write_summary(cfg.out, grid, rows, figures)
    print(sweep.format_table(grid, rows))
    print(f"wrote {csv_path}, {png_path} and a folder per cell in {cfg.out}")
    return 0

