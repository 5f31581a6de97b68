"""``wta bench``: the speed and memory figures of docs/measurements.md."""
from __future__ import annotations

import argparse
import dataclasses
import json

from wta_jax.agents.registry import ALGOS
from wta_jax.config import _f

PARAMS = False  # whether it takes --param NAME=VALUE (model constants)


@dataclasses.dataclass(frozen=True)
class Config:
    what: str = _f("prep", "what to measure (train includes plan; diagnostics: updates with the plasticity "
                           "diagnostics on and off)", ["prep", "model", "train", "plan", "diagnostics"])
    algo: str = _f("gsppo", "with --what train: gsppo (its full figures, then planning), another algorithm, or "
                            "all (the seven algorithms at 256 and 1,024 environments); with --what diagnostics: "
                            "that algorithm, or all seven",
                   ["all", *ALGOS])
    map: str | None = _f(None, "map for prep (default: the bundled map)")
    count: int = _f(20, "scenarios per family (prep) or per solver check (model)", low=1)
    seed: int = _f(12345, "seed of the benchmark's scenarios")
    policy: str | None = _f(None, "with --what plan: the trained policy whose guarded greedy planning is timed "
                                  "(default: the shipped one)")
    num_envs: tuple[int, ...] = _f((), "with --what train: the environment counts to measure (default: 64 256 "
                                       "1024 4096 for gsppo, 256 1024 for the others)")
    plan: bool = _f(True, "with --what train --algo gsppo: planning's figures after training's")
    json_out: str | None = _f(None, "also write the figures to this JSON file")


def run(cfg: Config, args: argparse.Namespace) -> int:
    from wta_jax import bench
    from wta_jax.io import atomic_write_text

    if cfg.what == "prep":
        res = bench.bench_prep(cfg.map, cfg.count, cfg.seed)
    elif cfg.what == "model":
        res = bench.bench_model(cfg.count, cfg.seed)
    elif cfg.what == "plan":
        res = bench.bench_plan(cfg.seed, policy_file=cfg.policy)
    elif cfg.what == "diagnostics":
        res = bench.bench_diagnostics(cfg.seed, ALGOS if cfg.algo == "all" else (cfg.algo,))
    else:
        counts = {"env_counts": cfg.num_envs} if cfg.num_envs else {}
        if cfg.algo == "gsppo":
            res = bench.bench_train(cfg.seed, **counts, plan=cfg.plan)
        else:
            res = bench.bench_algos(cfg.seed, ALGOS if cfg.algo == "all" else (cfg.algo,), **counts)
    if cfg.json_out:
        atomic_write_text(cfg.json_out, json.dumps(res, indent=2) + "\n")
    return 0
