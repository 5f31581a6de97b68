"""Subcommands beyond ``prep`` and ``render``; importing this module registers them with :mod:`wta_jax.cli`."""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys

from wta_jax.cli import COMMANDS, _f


@dataclasses.dataclass(frozen=True)
class BenchConfig:
    what: str = _f("prep", "what to measure", ["prep", "model", "train"])
    map: str | None = _f(None, "map for prep (default: the bundled map)")
    count: int = _f(20, "scenarios per family (prep) or per solver check (model)")
    seed: int = _f(12345, "seed of the benchmark's scenarios")
    json_out: str | None = _f(None, "also write the figures to this JSON file")


def cmd_bench(cfg: BenchConfig, args: argparse.Namespace) -> int:
    from wta_jax import bench
    from wta_jax.io import atomic_write_text

    if cfg.what == "prep":
        res = bench.bench_prep(cfg.map, cfg.count, cfg.seed)
    elif cfg.what == "model":
        res = bench.bench_model(cfg.count, cfg.seed)
    else:
        res = bench.bench_train(cfg.seed)
    if cfg.json_out:
        atomic_write_text(cfg.json_out, json.dumps(res, indent=2) + "\n")
    return 0


COMMANDS["bench"] = (BenchConfig, cmd_bench, "print speed and memory figures", False)


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    set: str = _f("scenarios.npz", "scenario set (.npz)")
    plans: str = _f("plans.json", "plan file (JSON, one plan per scenario)")
    json: bool = _f(False, "print exactly one JSON object instead of a table")


def cmd_eval(cfg: EvalConfig, args: argparse.Namespace) -> int:
    from wta_jax.evaluate import evaluate_file, format_table

    result = evaluate_file(cfg.set, cfg.plans)
    if cfg.json:
        print(json.dumps(result))
    else:
        print(format_table(result))
    return 0


@dataclasses.dataclass(frozen=True)
class SolveConfig:
    set: str = _f("scenarios.npz", "scenario set (.npz)")
    method: str = _f("local", "solver", ["exact", "ga", "greedy", "local", "random"])
    out: str = _f("plans.json", "output plan file (JSON)")
    seed: int = _f(0, "random seed (ga, local, random)")
    time_limit: float | None = _f(None, "seconds per scenario for the heuristics (local, ga run in rounds)")
    samples: int = _f(1, "random: best of this many rollouts")
    chains: int = _f(32, "local: parallel annealing chains")
    steps: int = _f(2000, "local: annealing steps per round")
    population: int = _f(128, "ga: population")
    generations: int = _f(200, "ga: generations per round")


def cmd_solve(cfg: SolveConfig, args: argparse.Namespace) -> int:
    import numpy as np

    from wta_jax.env import make_env_data
    from wta_jax.io import arrays_to_plans, load_set, set_params, write_plans
    from wta_jax.model import scenarios_from_set
    from wta_jax.solvers import solve

    data = load_set(cfg.set)
    params = set_params(data)
    env_data = make_env_data(scenarios_from_set(data), params)
    res = solve(cfg.method, params, env_data, seed=cfg.seed, time_limit=cfg.time_limit, samples=cfg.samples,
                chains=cfg.chains, steps=cfg.steps, population=cfg.population, generations=cfg.generations)
    write_plans(cfg.out, arrays_to_plans(res.target, res.path))
    s = len(res.found)
    missing = np.flatnonzero(~res.found)
    print(f"{cfg.method}: {s} scenarios, {res.seconds_per_scenario * 1000:.1f} ms per scenario (compile included), "
          f"feasible {res.found.mean():.1%}; wrote {cfg.out}")
    if missing.size:
        what = "no feasible plan exists" if cfg.method == "exact" else "no feasible plan found"
        print(f"{what} for scenarios {missing[:20].tolist()}{' ...' if missing.size > 20 else ''} "
              f"(their plans are all reserve)" if cfg.method == "exact" else
              f"{what} for scenarios {missing[:20].tolist()}", file=sys.stderr)
    return 0


COMMANDS["eval"] = (EvalConfig, cmd_eval, "score plans: J, T, M, S, De, V, feasible, path length, makespan", False)
COMMANDS["solve"] = (SolveConfig, cmd_solve, "plan with exact, ga, greedy, local or random", False)
