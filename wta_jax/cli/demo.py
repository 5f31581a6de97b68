"""``wta demo``: the main job in miniature on the bundled map: prepare, train, plan, compare with exact, render."""
from __future__ import annotations

import argparse
import dataclasses

from wta_jax.config import _f

PARAMS = False  # whether it takes --param NAME=VALUE (model constants)


@dataclasses.dataclass(frozen=True)
class Config:
    out: str = _f("demo", "folder for the demo's files")
    map: str | None = _f(None, "map (default: the bundled Helsinki map)")
    train_count: int = _f(200, "training scenarios (s1)", low=1)
    test_count: int = _f(32, "held-out scenarios (s1, another seed)", low=1)
    updates: int = _f(40, "PPO updates", low=1)
    num_envs: int = _f(256, "environments", low=1)
    samples: int = _f(16, "sampled rollouts per scenario for the sampled plan", low=0)


def run(cfg: Config, args: argparse.Namespace) -> int:
    """The main job in miniature: prepare, train, plan, compare with exact, render."""
    import os

    from wta_jax.preprocessing.scenarios import generate_set, load_map, write_set
    from wta_jax.params import Params

    os.makedirs(cfg.out, exist_ok=True)
    params = Params().to_dict()
    ctx = load_map(cfg.map, params)
    paths = {}
    for name, count, seed in (("train", cfg.train_count, 0), ("test", cfg.test_count, 1)):
        paths[name] = os.path.join(cfg.out, f"{name}.npz")
        if not os.path.exists(paths[name]):
            write_set(paths[name], generate_set(ctx, "s1", count, seed, params, workers=os.cpu_count() or 1))
    import jax

    from wta_jax.env import make_env_data
    from wta_jax.io import arrays_to_plans, load_set, set_params, write_plans
    from wta_jax.evaluate import gap_to_exact
    from wta_jax.model import scenarios_from_set
    from wta_jax.policy import load_policy
    from wta_jax.plan import plan_set
    from wta_jax.render import render_scenario
    from wta_jax.agents.gsppo import GsppoConfig
    from wta_jax.training.driver import train_run
    from wta_jax.solvers import solve

    train = load_set(paths["train"])
    p = set_params(train)
    run_dir = os.path.join(cfg.out, "run")
    train_run(GsppoConfig(updates=cfg.updates, num_envs=cfg.num_envs), p,
              make_env_data(scenarios_from_set(train), p), run_dir, chunk=10, record={"train_set": paths["train"]})
    test = load_set(paths["test"])
    data = make_env_data(scenarios_from_set(test), p)
    exact = solve("exact", p, data)
    write_plans(os.path.join(cfg.out, "plans_exact.json"), arrays_to_plans(exact.target, exact.path))
    policy = load_policy(os.path.join(run_dir, "params.msgpack"))
    print(f"held-out s1 scenarios: {data.num_scenarios}; exact {exact.seconds_per_scenario * 1000:.0f} ms per scenario")
    for label, s in (("greedy", 0), (f"best of {cfg.samples}", cfg.samples)):
        t, q = plan_set(policy, p, data, s, jax.random.PRNGKey(0))
        g = gap_to_exact(data, p, t, q, exact)
        name = "plans_greedy.json" if s == 0 else "plans_sampled.json"
        write_plans(os.path.join(cfg.out, name), arrays_to_plans(t, q))
        print(f"policy, {label:12s}: feasible {g['feasible']:6.1%}, mean gap to exact {100 * g['mean_gap']:6.2f} %")
    plans = arrays_to_plans(t, q)
    render_scenario(test, 0, os.path.join(cfg.out, "plan.png"), plan=plans[0],
                    title="held-out scenario 0: the policy's plan (best of samples)")
    print(f"wrote {cfg.out}/: train.npz, test.npz, run/ (params.msgpack, metrics.csv, learning_curve.png), "
          f"plans_*.json, plan.png")
    return 0
