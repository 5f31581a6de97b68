"""Short training runs of a few design variants, their training curves and their greedy plans on the
validation set (Helsinki s1, seed 555; never the held-out sets): what ``crossq_design.py`` and
``soft_entropy.py`` share.

Every run is ``wta train --algo A`` on the 1,000-scenario Helsinki training set with the variant's options;
a rerun skips the runs that finished. A row holds the mean training final ``J`` (stochastic episodes) over
updates 41-50, 91-100 and the last 10, the critic loss of the last 10 updates and its largest after the first
tenth of the run, the greedy plans' gap with and without the cover guard, and the units kept in reserve per
plan, all and the zh + hq among them (beside the exact optimum's).
"""
from __future__ import annotations

import csv
import json
import os
import subprocess
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

from evaluate_policy import load, make_set  # noqa: E402

RESULTS = os.path.join(HERE, "results")


def folder(name: str) -> str:
    return name.replace(", ", "_").replace(" ", "-")


def train_variants(runs: str, updates: int, variants: dict) -> None:
    """Train every variant ``name -> (algo, options)`` not yet finished in ``runs/<folder(name)>``."""
    train_set = make_set(None, "s1", 1000, 0, os.path.join(RESULTS, "sets", "train_s1_1000_0.npz"))
    wta = os.path.join(os.path.dirname(sys.executable), "wta")
    for name, (algo, options) in variants.items():
        out = os.path.join(runs, folder(name))
        if not os.path.exists(os.path.join(out, "params.msgpack")):
            subprocess.run([wta, "train", "--algo", algo, "--set", train_set, "--updates", str(updates),
                            "--out", out, *options], check=True)


def evaluate_variants(runs: str, variants: dict) -> tuple[list[dict], tuple[float, float]]:
    """One row per variant ``name -> (options, what)`` (see the module docstring), and the units the exact
    optimum keeps in reserve per plan: all, and zh + hq."""
    from wta_jax.evaluate import gap_to_exact
    from wta_jax.params import HQ, ZH
    from wta_jax.plan import load_policy, plan_set

    valid = make_set(None, "s1", 256, 555, os.path.join(RESULTS, "sets", "valid_s1_256_555.npz"))
    p, data, exact = load(valid)
    gain_units = np.isin(np.asarray(data.scen.unit_type), (ZH, HQ))  # the zh and hq: their group's gain
    rows = []
    for name, (options, what) in variants.items():
        out = os.path.join(runs, folder(name))
        with open(os.path.join(out, "metrics.csv"), encoding="utf-8") as fh:
            log = list(csv.DictReader(fh))
        J = np.array([float(r["mean_final_J"]) for r in log])
        loss = np.array([float(r["critic_loss"]) for r in log])
        pol = load_policy(os.path.join(out, "params.msgpack"))
        row = {"variant": name, "options": " ".join(options), "what": what,
               "J_41_50": float(J[40:50].mean()), "J_91_100": float(J[90:100].mean()),
               "J_last10": float(J[-10:].mean()), "critic_loss_last10": float(loss[-10:].mean()),
               "critic_loss_max": float(loss[len(loss) // 10:].max())}
        for guard in (True, False):
            t, q = plan_set(pol, p, data, 0, guard=guard)
            g = gap_to_exact(data, p, t, q, exact)
            key = "guarded" if guard else "unguarded"
            row[f"{key}_feasible"], row[f"{key}_gap"] = g["feasible"], g["mean_gap"]
            if guard:
                row["reserve_per_scenario"] = float((t < 0).sum(1).mean())
                row["zh_hq_reserve_per_scenario"] = float(((t < 0) & gain_units).sum(1).mean())
        rows.append(row)
        print(row, flush=True)
    found = np.asarray(exact.found)
    res = np.asarray(exact.target)[found] < 0
    return rows, (float(res.sum(1).mean()), float((res & gain_units[found]).sum(1).mean()))


def command(script: str, args, default_updates: int, first_screen: list[str], default_name: str) -> str:
    """The command line that reproduces a screen: ``python experiments/<script>`` and the options of ``args``
    (``updates``, ``variants``, ``name``) that differ from the script's defaults."""
    line = f"python experiments/{script}" + (f" --updates {args.updates}" if args.updates != default_updates else "")
    if args.variants != first_screen:
        line += " --variants " + " ".join(f"'{v}'" for v in args.variants)
    return line + (f" --name {args.name}" if args.name != default_name else "")


def write_results(name: str, updates: int, rows: list[dict], intro: str) -> str:
    """``experiments/results/<name>.json`` and ``.md`` (``intro``, then the table); returns the Markdown."""
    from wta_jax.io import atomic_write_text

    atomic_write_text(os.path.join(RESULTS, name + ".json"), json.dumps({"updates": updates, "rows": rows}, indent=2))
    lines = [intro, "",
             "| variant | options | J, updates 41-50 | 91-100 | last 10 | critic loss, last 10 | max | greedy gap "
             "(guard) | reserve per plan | of them zh + hq | feasible without guard | gap without guard |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        lines.append(f"| {r['variant']} | `{r['options']}` | {r['J_41_50']:.2f} | {r['J_91_100']:.2f} | "
                     f"{r['J_last10']:.2f} | {r['critic_loss_last10']:.3g} | {r['critic_loss_max']:.3g} | "
                     f"{100 * r['guarded_gap']:.2f} % | {r['reserve_per_scenario']:.2f} | "
                     f"{r['zh_hq_reserve_per_scenario']:.2f} | {r['unguarded_feasible']:.1%} | "
                     f"{100 * r['unguarded_gap']:.2f} % |")
    text = "\n".join(lines) + "\n"
    atomic_write_text(os.path.join(RESULTS, name + ".md"), text)
    return text
