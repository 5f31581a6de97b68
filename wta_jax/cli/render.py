"""``wta render``: draw a scenario of a set (and a plan) as a PNG."""
from __future__ import annotations

import argparse
import dataclasses

from wta_jax.config import _f

PARAMS = False  # whether it takes --param NAME=VALUE (model constants)


@dataclasses.dataclass(frozen=True)
class Config:
    set: str = _f("scenarios.npz", "scenario set (.npz)")
    index: int = _f(0, "scenario index in the set", low=0)
    plans: str | None = _f(None, "plan file (JSON) to draw")
    out: str = _f("scenario.png", "output PNG")
    candidates: bool = _f(True, "draw every candidate path faintly")


def run(cfg: Config, args: argparse.Namespace) -> int:
    from wta_jax.io import check_output, load_plans, load_set, plans_to_arrays
    from wta_jax.render import render_scenario

    check_output(cfg.out, "picture")
    data = load_set(cfg.set)
    if not 0 <= cfg.index < data["path_valid"].shape[0]:
        raise ValueError(f"--index {cfg.index} out of range 0..{data['path_valid'].shape[0] - 1} of {cfg.set}")
    plan = None
    if cfg.plans:
        plans = load_plans(cfg.plans)
        plans_to_arrays(plans, data)  # validates every plan against the set
        plan = plans[cfg.index]
    render_scenario(data, cfg.index, cfg.out, plan=plan, candidates=cfg.candidates)
    print(f"wrote {cfg.out}")
    return 0
