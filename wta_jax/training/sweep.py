"""Hyperparameter sweeps (``wta sweep``): a grid of training options times seeds, trained as one program.

A grid is a few options with a few values each; its cells are every combination. A float option that the
algorithm's update only computes with (learning rates, entropy bonuses, NPE's betas, the clip range, ...) is an
*input* of the compiled program, one value a run, vmapped with the seeds as PureJaxRL vmaps its seeds: every
cell and seed of the grid trains in the same program (:func:`wta_jax.training.driver.programs`). An option that
changes the program itself (an integer size such as ``num_envs`` or ``update_epochs``, or a float the code
branches on, such as ``imitation_coef > 0``) cannot be an input: the cells are grouped by those values and each
group is one program, trained one after the other.

Each cell is written to ``<out>/cell<c>_<name>=<value>...`` as a plain ``wta train`` with the cell's values
writes its run (``params_seed{k}.msgpack``, ``params.msgpack``, ``metrics.csv``, ``config.json``, learning
curve; no temperature calibration); each program's checkpoints and record stay in ``<out>/program<g>``. A run
that goes non-finite is recorded (``diverged`` in its cell's ``config.json``) and the others train on. The
summary scores every cell: the training episodes' final normalised reward and ``J`` (mean of the last tenth of
the updates) and, on a validation set, its seeds' greedy plans' gap to the exact optimum; ``summary.csv`` and
``summary.png``. A second call with the same ``--out`` reuses the cells trained with the same options.

Example:
    >>> grid = parse_grid(GsppoConfig, ["lr-start=3e-4,1e-3", "npe-encoder=0,1e-3"])  # doctest: +SKIP
    >>> cells(grid)  # doctest: +SKIP
    [{'lr_start': 0.0003, 'npe_encoder': 0.0}, {'lr_start': 0.0003, 'npe_encoder': 0.001}, ...]
"""
from __future__ import annotations

import csv
import dataclasses
import io
import itertools
import os
import typing
from typing import Any

import numpy as np

from wta_jax.io import atomic_write_text


def parse_grid(cls: type, items: typing.Sequence[str]) -> dict[str, tuple]:
    """``--grid NAME=V1,V2,...`` items as ``{field: values}`` of the config class ``cls`` (numeric fields only;
    each value of the field's type; a field given twice is an error)."""
    hints = typing.get_type_hints(cls)
    fields = {f.name for f in dataclasses.fields(cls)}
    grid: dict[str, tuple] = {}
    for item in items:
        name, sep, values = item.partition("=")
        field = name.strip().lstrip("-").replace("-", "_")
        option = "--" + field.replace("_", "-")
        if not sep or not values.strip():
            raise ValueError(f"--grid needs NAME=V1,V2,..., got {item!r}")
        if field not in fields:
            raise ValueError(f"--grid: {cls.__name__} has no option {option}")
        tp = hints[field]
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        tp = args[0] if args else tp
        if tp not in (int, float):
            raise ValueError(f"--grid: {option} is not a numeric option")
        if field in grid:
            raise ValueError(f"--grid: {option} is given twice")
        try:
            parsed = tuple(tp(v) if tp is float else int(v) for v in values.split(","))
        except ValueError:
            raise ValueError(f"--grid {option}: {values!r} are not {tp.__name__} values") from None
        if len(set(parsed)) != len(parsed):
            raise ValueError(f"--grid {option}: a value is repeated in {values!r}")
        grid[field] = parsed
    if not grid:
        raise ValueError("wta sweep needs at least one --grid NAME=V1,V2,...")
    return grid


def cells(grid: dict[str, tuple]) -> list[dict[str, Any]]:
    """Every combination of the grid's values, the first option's varying slowest."""
    names = list(grid)
    return [dict(zip(names, combo)) for combo in itertools.product(*(grid[n] for n in names))]


def cell_name(index: int, values: dict[str, Any]) -> str:
    """A cell's folder name: ``cell03_lr-start=0.001_npe-encoder=0``."""
    return f"cell{index:02d}_" + "_".join(f"{k.replace('_', '-')}={v:g}" for k, v in values.items())


def programs_of(all_cells: list[dict[str, Any]], traced: tuple[str, ...]) -> list[tuple[dict, list[int]]]:
    """The cells grouped into programs: ``[(static values, cell indices)]``, one group per combination of the
    values that are not ``traced`` (a single group when all are)."""
    groups: dict[tuple, list[int]] = {}
    for i, cell in enumerate(all_cells):
        key = tuple((k, v) for k, v in cell.items() if k not in traced)
        groups.setdefault(key, []).append(i)
    return [(dict(key), index) for key, index in groups.items()]


# --------------------------------------------------------------------------------------------- the summary
SUMMARY_COLUMNS = ("final_normalised_reward", "final_J", "final_feasible_share", "validation_gap",
                   "validation_feasible")


def check_trained(folder: str, cfg, seeds: int, seed: int, data, chunk: int) -> None:
    """A cell's folder from an earlier call trained with this cell's config, seeds and seed (a ``ValueError``
    naming the difference otherwise: the sweep reuses only what it would train)."""
    import json

    from wta_jax.training.driver import resolve_updates

    with open(os.path.join(folder, "config.json"), encoding="utf-8") as fh:
        old = json.load(fh)
    resolved, _ = resolve_updates(cfg, int(data.scen.unit_type.shape[1]), max(1, min(chunk, cfg.updates)))
    want = json.loads(json.dumps(dataclasses.asdict(resolved)))
    got = old.get("train_config", {})
    diff = sorted(k for k in want if got.get(k) != want[k])
    if diff or old.get("seeds") != seeds or old.get("seed") != seed:
        what = ", ".join("--" + k.replace("_", "-") for k in diff) or "--seeds / --seed"
        raise ValueError(f"{folder} was trained with another {what}; give this sweep another --out")


def final_figures(rows: list[dict], updates: int, seeds: int, diverged: set[int] = frozenset()) \
        -> dict[str, list[float]]:
    """Per seed: the mean of the last tenth of the updates of the training episodes' normalised reward, ``J``
    and feasible share (``metrics.csv`` rows); NaN for the ``diverged`` seeds."""
    tail = max(1, updates // 10)
    out: dict[str, list[float]] = {"final_normalised_reward": [], "final_J": [], "final_feasible_share": []}
    for s in range(seeds):
        if s in diverged:
            for v in out.values():
                v.append(float("nan"))
            continue
        last = [r for r in rows if r["seed"] == s and r["update"] > updates - tail]
        out["final_normalised_reward"].append(float(np.mean([r["normalised_reward"] for r in last])))
        out["final_J"].append(float(np.mean([r["mean_final_J"] for r in last])))
        out["final_feasible_share"].append(float(np.mean([r["feasible_share"] for r in last])))
    return out


def validation_figures(folder: str, seeds: int, p, data, exact, diverged: set[int] = frozenset()) \
        -> dict[str, list[float]]:
    """Per seed of a cell: its greedy plans' mean gap to the exact optimum on a validation set and their
    feasible share (``wta plan``'s default decoding); NaN for the ``diverged`` seeds."""
    from wta_jax.evaluate import gap_to_exact
    from wta_jax.plan import plan_set
    from wta_jax.policy import load_policy

    gap, feasible = [], []
    for s in range(seeds):
        if s in diverged:
            gap.append(float("nan"))
            feasible.append(float("nan"))
            continue
        policy = load_policy(os.path.join(folder, f"params_seed{s}.msgpack"))
        g = gap_to_exact(data, p, *plan_set(policy, p, data, 0), exact)
        gap.append(g["mean_gap"])
        feasible.append(g["feasible"])
    return {"validation_gap": gap, "validation_feasible": feasible}


def summary_rows(grid: dict[str, tuple], all_cells: list[dict], folders: list[str],
                 figures: list[dict[str, list[float]]]) -> list[dict]:
    """One row a cell: its values, and each figure's mean and sample standard deviation over seeds."""
    rows = []
    for i, (cell, folder, fig) in enumerate(zip(all_cells, folders, figures)):
        row: dict[str, Any] = {"cell": i, "folder": os.path.basename(folder), **cell}
        for key in SUMMARY_COLUMNS:
            v = np.asarray(fig.get(key, []), float)
            v = v[np.isfinite(v)]
            row[f"{key}_mean"] = float(v.mean()) if v.size else float("nan")
            row[f"{key}_std"] = float(v.std(ddof=1)) if v.size > 1 else float("nan")
        row["seeds"] = len(next(iter(fig.values())))
        rows.append(row)
    return rows


def write_summary(out: str, grid: dict[str, tuple], rows: list[dict], figures: list[dict]) -> tuple[str, str]:
    """``<out>/summary.csv`` and ``<out>/summary.png`` (each cell's figure, seeds as dots, mean and sample
    standard deviation as a bar): the validation gap where there is one, else the final normalised reward."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]))
    w.writeheader()
    w.writerows(rows)
    csv_path = os.path.join(out, "summary.csv")
    atomic_write_text(csv_path, buf.getvalue())

    from wta_jax.render import plt, save_figure

    key = "validation_gap" if any(np.isfinite(f.get("validation_gap", [np.nan])).any() for f in figures) \
        else "final_normalised_reward"
    scale = 100.0 if key == "validation_gap" else 1.0
    fig, ax = plt.subplots(figsize=(max(6.0, 0.45 * len(rows) + 2), 4.2))
    for i, f in enumerate(figures):
        v = np.asarray(f[key], float) * scale
        ax.plot(np.full(v.shape, i), v, "o", ms=3.5, color="C0", alpha=0.6)
        ok = v[np.isfinite(v)]
        if ok.size:
            ax.errorbar(i, ok.mean(), yerr=ok.std(ddof=1) if ok.size > 1 else 0.0, fmt="_", ms=14, color="C3",
                        capsize=3)
    labels = [", ".join(f"{k.replace('_', '-')}={r[k]:g}" for k in grid) for r in rows]
    ax.set_xticks(range(len(rows)), labels, rotation=60, ha="right", fontsize=7)
    ax.set_ylabel("validation gap to the exact optimum (%)" if key == "validation_gap"
                  else "final normalised reward")
    ax.set_title(f"wta sweep: {len(rows)} cells, seeds as dots, mean +- sample std", fontsize=9)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    png_path = os.path.join(out, "summary.png")
    save_figure(fig, png_path, dpi=120)
    return csv_path, png_path


def format_table(grid: dict[str, tuple], rows: list[dict]) -> str:
    """The summary as text, best validation gap (else best final reward) first."""
    has_val = any(np.isfinite(r["validation_gap_mean"]) for r in rows)
    key = "validation_gap_mean" if has_val else "final_normalised_reward_mean"
    order = sorted(rows, key=lambda r: (r[key] if np.isfinite(r[key]) else np.inf) * (1 if has_val else -1))
    head = [k.replace("_", "-") for k in grid] + ["final normalised reward", "final J"]
    head += ["validation gap %", "validation feasible"] if has_val else []
    lines = ["  ".join(head)]
    for r in order:
        cols = [f"{r[k]:g}" for k in grid]
        cols += [f"{r['final_normalised_reward_mean']:.4f} +- {r['final_normalised_reward_std']:.4f}",
                 f"{r['final_J_mean']:.4f}"]
        if has_val:
            cols += [f"{100 * r['validation_gap_mean']:.2f} +- {100 * r['validation_gap_std']:.2f}",
                     f"{r['validation_feasible_mean']:.1%}"]
        lines.append("  ".join(cols))
    return "\n".join(lines)
