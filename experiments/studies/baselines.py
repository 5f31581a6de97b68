"""The RL baselines beside GSPPO at equal environment steps: train (skipped where a run exists), then greedy
plans on held-out s1 sets of the training map (Helsinki, seed 999) and of a map never trained on (Zug).

    python -m experiments baselines                                  # GSPPO's budget: 4,300,800 steps, 3 seeds
    python -m experiments baselines --env-steps 1792000 --seeds 3    # 42 % of it

Each seed is its own `wta train --seed S --seeds 1` run (so seeds can be added to a finished study and an
interrupted one resumes); its folder is ``checkpoints/baselines/<name>_<env_steps>_seed<S>``, whose
``params.msgpack`` and ``config.json`` are committed (so a study keeps its finished runs wherever it is continued,
and a run with them is never retrained; see checkpoints/README.md), beside ``curve.csv``, the learning curve
cut from ``metrics.csv`` (whose diagnostics are too large to keep), with each algorithm's critic loss and its
critic's weight change; ``--algos`` also takes the ablations of ``VARIANTS``. Writes
``experiments/results/<name>.json`` and ``.md`` (``--name``, default ``baselines``): per algorithm the mean and
spread over seeds, and per policy and set the greedy plans with and without the cover guard (feasible share, mean
gap to the exact optimum), beside the default run's GSPPO policy, AGA and the myopic greedy heuristic; per run its
critic shocks (updates whose critic loss is over 30 times the median of the 20 before); and ``<name>_curves.png``,
each algorithm's learning curve (mean over its seeds, their range shaded) from the runs' ``curve.csv``.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import time

import numpy as np

from experiments import common, stats

# Ablations, trained and scored like the algorithms: name -> (algo, extra `wta train` options).
VARIANTS = {"crossq-nobrn": ("crossq", ["--critic-norm", "none"]),
            "crossq-polyak": ("crossq", ["--target-tau", "0.005"]),  # bootstraps from Polyak-averaged critics
            "crossq-separate": ("crossq", ["--critic-norm", "separate", "--no-norm-weights", "--norm-terminal"]),
            "crossq-terminal": ("crossq", ["--norm-terminal"])}  # terminal next states in the statistics


def run_folder(name: str, env_steps: int, seed: int) -> str:
    return os.path.join(common.ROOT, "checkpoints", "baselines", f"{name}_{env_steps}_seed{seed}")


CURVE_WINDOW = 14_336  # env steps each plotted point averages over: one GSPPO update (512 environments x 28 steps)
CURVE_COLUMNS = ("update", "env_steps", "mean_final_J", "feasible_share", "normalised_reward")
# Kept too where the run has them: each algorithm's critic loss and the critic's weight change in the update
# (SAC, CrossQ: the twin critics; Rainbow: its C51 loss, the head; GSPPO, PPO: the value function).
CRITIC_LOSSES = {"critic_loss": "change_critic", "loss": "change_head", "value_loss": "change_value"}
CRITIC_COLUMNS = tuple(c for pair in CRITIC_LOSSES.items() for c in pair)
SHOCK_FACTOR, SHOCK_WINDOW = 30.0, 20  # a critic shock: a loss over 30 times the median of the 20 updates before


def csv_header(path: str) -> list[str]:
    """The column names of a CSV file (its first line)."""
    with open(path, encoding="utf-8") as fh:
        return fh.readline().strip().split(",")


def keep_curve(out: str) -> None:
    """Write ``<out>/curve.csv`` from the run's ``metrics.csv``: ``CURVE_COLUMNS`` of every update, and the
    ``CRITIC_COLUMNS`` it has. Once: an existing curve is rewritten only to add critic columns it lacks."""
    from wta_jax.io import atomic_write_text

    src, dst = os.path.join(out, "metrics.csv"), os.path.join(out, "curve.csv")
    if not os.path.exists(src):
        return
    columns = CURVE_COLUMNS + tuple(c for c in CRITIC_COLUMNS if c in csv_header(src))
    if os.path.exists(dst) and set(columns) <= set(csv_header(dst)):
        return  # (the headers only: metrics.csv is up to 1 MB a run)
    with open(src, encoding="utf-8", newline="") as fh:
        rows = list(csv.DictReader(fh))
    lines = [",".join(columns)] + [",".join(r[c] for c in columns) for r in rows]
    atomic_write_text(dst, "\n".join(lines) + "\n")


def read_curve(out: str) -> dict[str, np.ndarray] | None:
    """The columns of ``<out>/curve.csv`` by name (None when the run has none)."""
    path = os.path.join(out, "curve.csv")
    if not os.path.exists(path):
        return None
    table = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {c: table[:, i] for i, c in enumerate(csv_header(path))}


def critic_shocks(curve: dict[str, np.ndarray]) -> list[int] | None:
    """The updates whose critic loss (``CRITIC_LOSSES``) is over ``SHOCK_FACTOR`` times the median of the
    ``SHOCK_WINDOW`` updates before (None for a run without a critic loss in its curve)."""
    name = next((c for c in CRITIC_LOSSES if c in curve), None)
    if name is None:
        return None
    loss = curve[name]
    return [int(curve["update"][i]) for i in range(SHOCK_WINDOW, len(loss))
            if loss[i] > SHOCK_FACTOR * np.median(loss[i - SHOCK_WINDOW:i])]


def draw_curves(runs: dict, out: str, title: str) -> bool:
    """Plot each algorithm's normalised reward against env steps, a running mean over ``CURVE_WINDOW`` env steps:
    the mean over the seeds with a curve, their range shaded (an algorithm's runs share their update grid).
    False if no run has a curve."""
    from experiments.paper.suite import draw_reward_curves

    by_algo: dict[str, list] = {}
    for (algo, _), folder in runs.items():
        c = read_curve(folder)
        if c is not None:
            by_algo.setdefault(algo, []).append(c)
    if not by_algo:
        return False
    series = {}
    for algo, curves in by_algo.items():
        n = min(len(c["env_steps"]) for c in curves)
        x = curves[0]["env_steps"][:n]
        y = np.stack([c["normalised_reward"][:n] for c in curves])
        # The same window of env steps for every algorithm (an off-policy update's episodes are few: noisy).
        k = max(1, min(n, round(CURVE_WINDOW / max(x[0], 1.0))))
        y = np.stack([np.convolve(row, np.ones(k) / k, mode="valid") for row in y])
        label = f"{algo} ({len(curves)} seed{'s' if len(curves) > 1 else ''})"
        series[algo] = (label, x[k - 1:], y.mean(0), y.min(0), y.max(0))
    draw_reward_curves(series, out, "symmetric log scale", (-0.3, 0.01), "the same, linear, near the optimum",
                       ylabel="normalised reward -(J / J* - 1) of the training episodes", suptitle=title)
    return True


def stale_options(out: str, algo: str, extra: list[str]) -> dict:
    """The options a run in ``out`` was trained with that differ from ``wta train``'s defaults today, the budget
    and a variant's own options (``extra``) aside: ``{name: (recorded, today)}`` (a run of older defaults
    must not be reused, nor resumed, as a run of today's)."""
    import dataclasses

    from wta_jax.agents.registry import config_class

    with open(os.path.join(out, "config.json"), encoding="utf-8") as fh:
        recorded = json.load(fh)["train_config"]
    today = dataclasses.asdict(config_class(algo)(algo=algo))
    own = {f[2:].replace("-", "_") for f in extra if f.startswith("--")}
    own |= {f[3:] for f in own if f.startswith("no_")}
    return {k: (recorded.get(k, v), v) for k, v in today.items()
            if k not in own | {"updates", "env_steps", "diagnostics"} and recorded.get(k, v) != v}


def check_defaults(out: str, algo: str, extra: list[str]) -> None:
    stale = stale_options(out, algo, extra)
    if stale:
        said = ", ".join(f"{k} {a} (today {b})" for k, (a, b) in stale.items())
        raise SystemExit(f"{out} was trained with {said}: move it away before training today's defaults there")


def train(name: str, env_steps: int, seed: int, train_set: str) -> str:
    """One seed of an algorithm or variant (:func:`experiments.common.train_run`: a finished run is reused), after
    checking that a run already there was trained with today's defaults."""
    algo, extra = VARIANTS.get(name, (name, []))
    out = run_folder(name, env_steps, seed)
    if os.path.exists(os.path.join(out, "config.json")):
        check_defaults(out, algo, extra)
    common.train_run(out, algo, train_set, ["--env-steps", str(env_steps), "--seed", str(seed), "--seeds", "1",
                                            *extra], label=name)
    keep_curve(out)  # now, so a study cut short still has the curve of every run it finished
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--algos", nargs="+", default=["gsppo", "ppo", "rainbow", "sac", "crossq"],
                    help=f"algorithms (or ablations: {', '.join(VARIANTS)})")
    ap.add_argument("--name", default="baselines", help="results file stem in experiments/results/")
    ap.add_argument("--eval-only", action="store_true", help="score the finished runs, train nothing")
    ap.add_argument("--train-only", action="store_true", help="train the missing runs, score nothing")
    ap.add_argument("--env-steps", type=int, default=4_300_800, help="per seed (GSPPO's default run: 4,300,800)")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--count", type=int, default=256)
    args = ap.parse_args(argv)
    sets = {where: common.held_out_set("s1", where, args.count) for where in ("helsinki", "zug")}
    if args.eval_only:  # score the finished runs only (seeds missing from an algorithm are left out)
        runs = {(a, s): run_folder(a, args.env_steps, s) for a in args.algos for s in range(args.seeds)
                if common.finished(run_folder(a, args.env_steps, s))}
        for (a, s), out in runs.items():
            stale = stale_options(out, *VARIANTS.get(a, (a, [])))
            if stale:
                print(f"note: {out} was trained with options that are no longer the defaults: {stale}", flush=True)
    else:
        # Seed by seed across the algorithms: a study cut short (3 seeds of the three baselines at GSPPO's budget
        # take this CPU about 6 h) still has every algorithm at its first seeds.
        train_set = common.training_set("s1", 1000, 0)
        runs = {(a, s): train(a, args.env_steps, s, train_set) for s in range(args.seeds) for a in args.algos}
        runs = {(a, s): runs[a, s] for a in args.algos for s in range(args.seeds)}  # the tables' order
    for out in runs.values():  # runs trained before, or by the same `wta train` command from elsewhere
        keep_curve(out)
    seeds_of = {a: [s for (b, s) in runs if b == a] for a in args.algos}
    if args.train_only:
        return None
    from wta_jax.evaluate import gap_to_exact
    from wta_jax.plan import plan_set
    from wta_jax.policy import load_policy
    from wta_jax.solvers import solve

    results = {"env_steps_per_seed": args.env_steps, "seeds": args.seeds, "sets": {}, "runs": {}, "summary": {}}
    for (algo, s), out in runs.items():
        with open(os.path.join(out, "config.json"), encoding="utf-8") as fh:
            summary = json.load(fh)["summary"]
        curve = read_curve(out)
        results["runs"][f"{algo} seed {s}"] = {"folder": common.rel(out), "seconds": summary["seconds"],
                                               "env_steps": summary["env_steps"], "updates": summary["updates"],
                                               "critic_shocks": critic_shocks(curve) if curve else None}
    policies = {"gsppo (default run, 4.3M steps)": common.DEFAULT_RUN}
    for (algo, s), out in runs.items():
        policies[f"{algo} seed {s}"] = os.path.join(out, "params.msgpack")
    for name, path in sets.items():
        p, data, exact = common.load(path)
        rows = {}
        for method, label in (("greedy", "myopic greedy heuristic"), ("ga", "AGA (wta solve --method ga)")):
            t0 = time.perf_counter()
            g = solve(method, p, data)
            rows[label] = {**gap_to_exact(data, p, g.target, g.path, exact), "seconds": time.perf_counter() - t0}
        for label, file in policies.items():
            pol = load_policy(file)
            for guard in (True, False):
                t0 = time.perf_counter()
                t, q = plan_set(pol, p, data, 0, guard=guard)
                rows[f"{label}{'' if guard else ' unguarded'}"] = {
                    **gap_to_exact(data, p, t, q, exact), "seconds": time.perf_counter() - t0}
        results["sets"][name] = rows
        for label, r in rows.items():
            print(f"{name:9s} {label:32s} feasible {r['feasible']:6.1%}  mean gap {100 * r['mean_gap']:6.2f} %",
                  flush=True)
        for algo in args.algos:
            if not seeds_of[algo]:
                continue
            per = lambda key, suffix="": [rows[f"{algo} seed {s}{suffix}"][key] for s in seeds_of[algo]]  # noqa
            results["summary"].setdefault(algo, {})[name] = {
                "mean_gap": float(np.mean(per("mean_gap"))), "std_gap": stats.sample_std(per("mean_gap")) if len(seeds_of[algo]) > 1 else 0.0,
                "feasible": float(np.mean(per("feasible"))),
                "feasible_unguarded": float(np.mean(per("feasible", " unguarded"))),
                "mean_gap_unguarded": float(np.mean(per("mean_gap", " unguarded"))), "seeds": len(seeds_of[algo])}
    cmd = (f"`python -m experiments baselines --env-steps {args.env_steps} --seeds {args.seeds} --algos "
           f"{' '.join(args.algos)}{'' if args.name == 'baselines' else ' --name ' + args.name}`")
    plural = "s" if args.seeds > 1 else ""
    lines = [f"Greedy plans (cover guard on; feasible share without it in brackets), {args.count} held-out s1 "
             f"scenarios per map, gap to the exact optimum. Every algorithm trained {args.env_steps:,} env steps per "
             f"seed (GSPPO and PPO: rounded up to whole updates), {args.seeds} seed{plural}, on the 1,000-scenario "
             f"Helsinki training set ({cmd}); mean +- sample std over seeds.",
             "", "| algorithm | Helsinki feasible (unguarded) | Helsinki mean gap | Zug feasible (unguarded) | "
             "Zug mean gap | wall time per seed |", "| --- | --- | --- | --- | --- | --- |"]
    for label in ("myopic greedy heuristic", "AGA (wta solve --method ga)"):
        h, z = results["sets"]["helsinki"][label], results["sets"]["zug"][label]
        lines.append(f"| {label} | {h['feasible']:.1%} | {100 * h['mean_gap']:.2f} % | {z['feasible']:.1%} | "
                     f"{100 * z['mean_gap']:.2f} % | solves in {h['seconds'] / args.count * 1e3:.1f} ms per scenario "
                     f"(compiling included) |")
    for algo, by_set in results["summary"].items():
        h, z = by_set["helsinki"], by_set["zug"]
        wall = np.mean([results["runs"][f"{algo} seed {s}"]["seconds"] for s in seeds_of[algo]]) / 60
        spread = (lambda r: f" +- {100 * r['std_gap']:.2f}" if r["seeds"] > 1 else "")  # noqa: E731 (no std of one)
        lines.append(f"| {algo} ({h['seeds']} seed{'s' if h['seeds'] > 1 else ''}) | {h['feasible']:.1%} "
                     f"({h['feasible_unguarded']:.1%}) | {100 * h['mean_gap']:.2f}{spread(h)} % | "
                     f"{z['feasible']:.1%} ({z['feasible_unguarded']:.1%}) | {100 * z['mean_gap']:.2f}{spread(z)} % | "
                     f"{wall:.1f} min |")
    lines += ["", "Per seed:", "", "| policy | Helsinki feasible | Helsinki mean gap | Zug feasible | Zug mean gap |",
              "| --- | --- | --- | --- | --- |"]
    for label in results["sets"]["helsinki"]:
        h, z = results["sets"]["helsinki"][label], results["sets"]["zug"][label]
        lines.append(f"| {label} | {h['feasible']:.1%} | {100 * h['mean_gap']:.2f} % | {z['feasible']:.1%} | "
                     f"{100 * z['mean_gap']:.2f} % |")
    lines += ["", f"Critic shocks: the updates whose critic loss is over {SHOCK_FACTOR:.0f} times the median of the "
              f"{SHOCK_WINDOW} updates before (SAC's and CrossQ's twin-critic loss, Rainbow's C51 loss, GSPPO's and "
              "PPO's value loss; '-': a run whose curve.csv has none).", "",
              "| run | updates | env steps per seed | wall time | critic shocks |", "| --- | --- | --- | --- | --- |"]
    for run, r in results["runs"].items():
        shocks = r["critic_shocks"]
        said = "-" if shocks is None else f"{len(shocks)}" + (f" ({', '.join(map(str, shocks))})" if shocks else "")
        lines.append(f"| {run} | {r['updates']} | {r['env_steps']:,} | {r['seconds'] / 60:.1f} min | {said} |")
    png = os.path.join(common.RESULTS, f"{args.name}_curves.png")
    title = (f"{args.env_steps:,} env steps per seed; mean over seeds, their range shaded; running mean over "
             f"{CURVE_WINDOW:,} env steps")
    if draw_curves(runs, png, title):
        lines += ["", f"Learning curves: [{args.name}_curves.png]({args.name}_curves.png) (from each run's curve.csv)."]
    common.write_result(common.RESULTS, args.name, results, "\n".join(lines))
    return results


if __name__ == "__main__":
    main()
