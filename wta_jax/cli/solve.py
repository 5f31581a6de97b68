"""``wta solve``: plans of a scenario set by a solver (exact, ga, greedy, highs, ils, local, random).

``highs`` writes each plan with ``J``, ``bound`` (a proven lower bound on the scenario's optimum ``J*``),
``gap`` (``J / bound - 1``, the certified gap) and ``optimal`` (true where the gap is within 1e-5)."""
from __future__ import annotations

import argparse
import dataclasses
import sys

from wta_jax.config import _f

PARAMS = False  # whether it takes --param NAME=VALUE (model constants)


@dataclasses.dataclass(frozen=True)
class Config:
    set: str = _f("scenarios.npz", "scenario set (.npz)")
    method: str = _f("local", "solver (highs: any size, each plan with a proven bound on the optimum)",
                     ["exact", "ga", "greedy", "highs", "ils", "local", "random"])
    out: str = _f("plans.json", "output plan file (JSON)")
    seed: int = _f(0, "random seed (ga, local, random)")
    seconds_per_scenario: float | None = _f(
        None, "seconds per scenario of wall time for the heuristics, compilation included (local, ils, ga run in "
              "rounds while one fits; the first round's compile cannot be interrupted, so a limit shorter than it "
              "keeps the greedy start plan); highs: seconds per scenario (default 30)", above=0,
        aliases=("--time-limit",))
    start: str | None = _f(None, "highs: plans to start from (a plan file for this set, e.g. wta plan's): the bound "
                                 "then certifies them, and the plans written are never worse")
    samples: int = _f(1, "random: best of this many rollouts", low=1)
    chains: int = _f(32, "local, ils: parallel annealing / iterated-descent chains", low=1)
    steps: int = _f(2000, "local: annealing steps per round", low=1)
    kicks: int = _f(32, "ils: kicks per chain per round (each moves 3 units, then descends)", low=1)
    population: int = _f(128, "ga: population", low=2)
    generations: int = _f(200, "ga: generations per round", low=1)


def run(cfg: Config, args: argparse.Namespace) -> int:
    import numpy as np

    from wta_jax.env import make_env_data
    from wta_jax.io import arrays_to_plans, check_output, load_set, set_params, write_plans
    from wta_jax.model import scenarios_from_set
    from wta_jax.solvers import solve

    check_output(cfg.out, "plan file")
    data = load_set(cfg.set)
    if cfg.method == "exact":  # before the derived quantities are computed
        from wta_jax.solvers.exact import MAX_UNITS, TooLargeError

        n_real = int(np.asarray(data.get("unit_mask", np.ones(data["unit_type"].shape, bool))).sum(axis=1).max())
        if n_real > MAX_UNITS:
            raise TooLargeError(f"exact handles at most {MAX_UNITS} units; {cfg.set} has {n_real}. Use --method "
                                f"local or ils (with --seconds-per-scenario)")
        if cfg.seconds_per_scenario is not None:
            print("note: --seconds-per-scenario does not bound the exact solver (it always runs to the optimum)",
                  file=sys.stderr)
    params = set_params(data)
    env_data = make_env_data(scenarios_from_set(data), params)
    starts = None
    if cfg.start is not None:
        if cfg.method != "highs":
            raise SystemExit("error: --start is for --method highs")
        from wta_jax.io import load_plans, plans_to_arrays

        starts = plans_to_arrays(load_plans(cfg.start), data)
    res = solve(cfg.method, params, env_data, seed=cfg.seed, time_limit=cfg.seconds_per_scenario, samples=cfg.samples,
                chains=cfg.chains, steps=cfg.steps, population=cfg.population, generations=cfg.generations,
                kicks=cfg.kicks, progress=f"solve {cfg.method}", wall_clock=True, starts=starts)
    if res.bound is not None:
        from wta_jax.solvers.certify import certified_plans, summary_line

        plans = certified_plans(params, env_data, res.target, res.path, res.bound)
    else:
        plans = arrays_to_plans(res.target, res.path)
    write_plans(cfg.out, plans)
    s = len(res.found)
    missing = np.flatnonzero(~res.found)
    print(f"{cfg.method}: {s} scenarios, {res.seconds_per_scenario * 1000:.1f} ms per scenario (compile included), "
          f"feasible {res.found.mean():.1%}; wrote {cfg.out}")
    if res.bound is not None:
        print(summary_line(plans))
    if missing.size:
        listed = f"{missing[:20].tolist()}{' ...' if missing.size > 20 else ''}"
        if cfg.method == "exact":
            print(f"no feasible plan exists for scenarios {listed} (their plans are all reserve)", file=sys.stderr)
        else:
            print(f"no feasible plan found for scenarios {listed}", file=sys.stderr)
    return 0
