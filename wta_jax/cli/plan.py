"""``wta plan``: plans of a scenario set by a trained policy (greedy, sampled, multi-start, polished)."""
from __future__ import annotations

import argparse
import dataclasses

from wta_jax.config import _f

PARAMS = False  # whether it takes --param NAME=VALUE (model constants)


@dataclasses.dataclass(frozen=True)
class Config:
    params: str | None = _f(None, "exported parameters (default: the shipped policy, installed with the package)")
    set: str = _f("scenarios.npz", "scenario set (.npz)")
    out: str = _f("plans.json", "output plan file (JSON)")
    samples: int = _f(0, "0: greedy decoding; S: best of the greedy plan and S sampled rollouts", low=0)
    temperature: float | None = _f(None, "sampling temperature of the --samples rollouts (> 1: more diverse); "
                                        "default: the policy's own, calibrated when it was made (wta "
                                        "calibrate), else wta_jax.plan.SAMPLE_TEMPERATURE", above=0)
    sampling: str = _f("target", "target: sample who goes where, take the best path; joint: sample (target, path)",
                       ["target", "joint"])
    seed: int = _f(0, "sampling seed")
    repair: bool = _f(False, "pass infeasible plans through single-move repair (feasible plans untouched)")
    guard: bool = _f(True, "greedy plans never take an action after which no feasible plan remains (the cover "
                           "guard, wta_jax.guard; exact on s1)")
    starts: int = _f(1, "multi-start: the best of greedy plans in this many unit orders (the first: the set's)", low=1)
    sample_seconds_per_scenario: float | None = _f(
        None, "seconds per scenario of drawing (batched: the set's scenarios times this for the whole set): "
              "rounds of --starts unit orders and --samples rollouts while one is expected to end in time, "
              "compilation included; the best plan found is kept", above=0, aliases=("--sample-seconds",))
    orders: str = _f("any", "unit orders of --starts (and of the samples with it): any permutation, or "
                            "within types only", ["any", "type"])
    polish_seconds_per_scenario: float | None = _f(
        None, "seconds per scenario of local search from the best plan (batched: the set's scenarios times this "
              "for the whole set; rounds while one is expected to end in time, compilation included)", above=0,
        aliases=("--polish",))
    polish_kicks: int = _f(0, "kicks per chain in a round of polishing (iterated descent; one round unless "
                              "--polish-seconds-per-scenario; 0: 8 when that is given)", low=0)
    polish_chains: int = _f(8, "iterated-descent chains per scenario when polishing", low=1)
    certify_seconds_per_scenario: float | None = _f(
        None, "then the certifying solver (wta solve --method highs) from each plan for this long: each plan is "
              "written with J, bound (a proven lower bound on the optimum), gap and optimal, and replaced where it "
              "finds a better one", above=0)


def run(cfg: Config, args: argparse.Namespace) -> int:
    import time

    import jax
    import numpy as np

    from wta_jax.env import make_env_data
    from wta_jax.io import arrays_to_plans, check_output, load_set, set_params, write_plans
    from wta_jax.model import cost_set, scenarios_from_set
    from wta_jax.policy import load_policy
    from wta_jax.plan import SAMPLE_TEMPERATURE, plan_set

    check_output(cfg.out, "plan file")  # (the options' ranges are checked with the options)
    policy = load_policy(cfg.params)
    temperature = cfg.temperature or policy.temperature or SAMPLE_TEMPERATURE
    data = load_set(cfg.set)
    p = set_params(data)
    env_data = make_env_data(scenarios_from_set(data), p)
    t0 = time.perf_counter()
    target, path = plan_set(policy, p, env_data, cfg.samples, jax.random.PRNGKey(cfg.seed), repair=cfg.repair,
                            temperature=temperature, sampling=cfg.sampling, guard=cfg.guard, starts=cfg.starts,
                            orders=cfg.orders, polish_kicks=cfg.polish_kicks,
                            polish_seconds=cfg.polish_seconds_per_scenario, polish_chains=cfg.polish_chains,
                            sample_seconds=cfg.sample_seconds_per_scenario, progress="plan",
                            wall_clock=True)
    dt = time.perf_counter() - t0
    plans = None
    if cfg.certify_seconds_per_scenario:
        from wta_jax.solvers import solve
        from wta_jax.solvers.certify import certified_plans, summary_line

        res = solve("highs", p, env_data, time_limit=cfg.certify_seconds_per_scenario,
                    starts=(np.asarray(target), np.asarray(path)), progress="certify")
        target, path = res.target, res.path
        plans = certified_plans(p, env_data, target, path, res.bound)
    fig = cost_set(env_data.scen, env_data.der, p, jax.numpy.asarray(target), jax.numpy.asarray(path))
    write_plans(cfg.out, plans or arrays_to_plans(target, path))
    s = target.shape[0]
    how = "greedy" if cfg.samples == 0 else f"best of {cfg.samples} samples at T = {temperature:g}"
    how += f", {cfg.starts} unit orders" if cfg.starts > 1 else ""
    how += (f", rounds for {cfg.sample_seconds_per_scenario:g} s per scenario"
            if cfg.sample_seconds_per_scenario else "")
    how += ", polished" if cfg.polish_seconds_per_scenario or cfg.polish_kicks else ""
    print(f"planned {s} scenarios ({how}) in "
          f"{dt:.2f} s, {1000 * dt / s:.2f} ms per scenario (compile included); mean J "
          f"{float(np.mean(fig.J)):.4f}, feasible {float(np.mean(fig.feasible)):.1%}; wrote {cfg.out}")
    if plans:
        print(summary_line(plans))
    return 0
