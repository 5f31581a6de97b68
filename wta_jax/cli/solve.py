"""``wta solve``: plans of a scenario set by a solver (exact, ga, greedy, ils, local, random)."""
from __future__ import annotations

import argparse
import dataclasses
import sys

from wta_jax.config import _f

PARAMS = False  # whether it takes --param NAME=VALUE (model constants)


@dataclasses.dataclass(frozen=True)
class Config:
    set: str = _f("scenarios.npz", "scenario set (.npz)")
    method: str = _f("local", "solver", ["exact", "ga", "greedy", "ils", "local", "random"])
    out: str = _f("plans.json", "output plan file (JSON)")
    seed: int = _f(0, "random seed (ga, local, random)")
    time_limit: float | None = _f(None, "seconds per scenario for the heuristics (local, ils, ga run in rounds)")
    samples: int = _f(1, "random: best of this many rollouts")
    chains: int = _f(32, "local, ils: parallel annealing / iterated-descent chains")
    steps: int = _f(2000, "local: annealing steps per round")
    kicks: int = _f(32, "ils: kicks per chain per round (each moves 3 units, then descends)")
    population: int = _f(128, "ga: population")
    generations: int = _f(200, "ga: generations per round")


def run(cfg: Config, args: argparse.Namespace) -> int:
    import numpy as np

    from wta_jax.env import make_env_data
    from wta_jax.io import arrays_to_plans, load_set, set_params, write_plans
    from wta_jax.model import scenarios_from_set
    from wta_jax.solvers import solve

    data = load_set(cfg.set)
    params = set_params(data)
    env_data = make_env_data(scenarios_from_set(data), params)
    res = solve(cfg.method, params, env_data, seed=cfg.seed, time_limit=cfg.time_limit, samples=cfg.samples,
                chains=cfg.chains, steps=cfg.steps, population=cfg.population, generations=cfg.generations,
                kicks=cfg.kicks)
    write_plans(cfg.out, arrays_to_plans(res.target, res.path))
    s = len(res.found)
    missing = np.flatnonzero(~res.found)
    print(f"{cfg.method}: {s} scenarios, {res.seconds_per_scenario * 1000:.1f} ms per scenario (compile included), "
          f"feasible {res.found.mean():.1%}; wrote {cfg.out}")
    if missing.size:
        listed = f"{missing[:20].tolist()}{' ...' if missing.size > 20 else ''}"
        if cfg.method == "exact":
            print(f"no feasible plan exists for scenarios {listed} (their plans are all reserve)", file=sys.stderr)
        else:
            print(f"no feasible plan found for scenarios {listed}", file=sys.stderr)
    return 0
