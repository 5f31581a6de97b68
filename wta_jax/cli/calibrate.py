"""``wta calibrate``: pick a policy's sampling temperature on validation scenarios and store it in its file."""
from __future__ import annotations

import argparse
import dataclasses

from wta_jax.config import _f

PARAMS = False  # whether it takes --param NAME=VALUE (model constants)


@dataclasses.dataclass(frozen=True)
class Config:
    params: str = _f("checkpoints/run/params.msgpack", "the exported policy to calibrate (its file is updated)")
    set: str = _f("validation.npz", "validation scenarios (a set the policy will not be scored on)")
    samples: int = _f(64, "sampled rollouts per scenario, as wta plan --samples will draw them", low=1)
    temperatures: tuple[float, ...] = _f((1.0, 2.0, 3.0, 5.0, 10.0), "the temperatures tried")
    seed: int = _f(0, "sampling seed")


def run(cfg: Config, args: argparse.Namespace) -> int:
    from wta_jax.calibrate import calibrate_temperature
    from wta_jax.env import make_env_data
    from wta_jax.io import load_set, set_params
    from wta_jax.model import scenarios_from_set
    from wta_jax.policy import load_policy, update_extra

    if not cfg.temperatures or min(cfg.temperatures) <= 0 or any(t != t for t in cfg.temperatures):
        raise ValueError(f"--temperatures must be positive numbers, got {list(cfg.temperatures)}")
    policy = load_policy(cfg.params)
    data = load_set(cfg.set)
    p = set_params(data)
    env_data = make_env_data(scenarios_from_set(data), p)
    best, rows = calibrate_temperature(policy, p, env_data, cfg.samples, tuple(cfg.temperatures), cfg.seed)
    for r in rows:
        mark = "  <- chosen" if r["temperature"] == best else ""
        print(f"T = {r['temperature']:g}: mean J {r['mean_J']:.4f}, feasible {r['feasible']:.1%}{mark}")
    update_extra(cfg.params, sample_temperature=best,
                 calibration={"set": cfg.set, "scenarios": env_data.num_scenarios, "samples": cfg.samples,
                              "rows": rows})
    print(f"wrote sample_temperature {best:g} into {cfg.params} (wta plan --samples uses it unless --temperature "
          f"is given)")
    return 0
