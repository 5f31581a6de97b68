"""``wta assign``: a user's own forces (FORCES.json) on a map to a plan (docs/assign.md)."""
from __future__ import annotations

import argparse

from wta_jax.assign import AssignConfig as Config

PARAMS = True  # whether it takes --param NAME=VALUE (model constants)


def run(cfg: Config, args: argparse.Namespace) -> int:
    """From a map and FORCES.json to plan.json, plan.geojson, plan.png, plan.md (and scenario.npz)."""
    from wta_jax.assign import assign

    assign(cfg, list(getattr(args, "param", []) or []))
    return 0
