"""``wta eval``: every figure of a plan (docs/model.md section 4) per scenario, and the means."""
from __future__ import annotations

import argparse
import dataclasses
import json

from wta_jax.config import _f

PARAMS = False  # whether it takes --param NAME=VALUE (model constants)


@dataclasses.dataclass(frozen=True)
class Config:
    set: str = _f("scenarios.npz", "scenario set (.npz)")
    plans: str = _f("plans.json", "plan file (JSON, one plan per scenario)")
    json: bool = _f(False, "print exactly one JSON object instead of a table")


def run(cfg: Config, args: argparse.Namespace) -> int:
    from wta_jax.evaluate import evaluate_file, format_table

    result = evaluate_file(cfg.set, cfg.plans)
    if cfg.json:
        print(json.dumps(result))
    else:
        print(format_table(result))
    return 0
