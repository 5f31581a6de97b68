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
