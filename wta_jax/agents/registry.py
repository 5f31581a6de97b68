"""The training algorithms: one table from the name ``wta train --algo`` takes to the module that trains it.

The contract (:class:`Algorithm`): an algorithm is one module of this package that offers

* ``CONFIG`` -- its frozen configuration dataclass, a subclass of :class:`wta_jax.agents.base.CommonConfig`
  (its fields become ``wta train`` options; ``CONFIG.ALGOS`` lists the names it trains);
* ``make_parts(config, params) -> (init, update)`` -- ``init(key, data)`` gives the runner state (a pytree whose
  ``params`` field is what is exported), ``update(runner, data) -> (runner, metrics)`` one update, pure and
  jittable; the driver (:mod:`wta_jax.training.driver`) scans it, vmaps seeds, checkpoints and exports;
* ``METRICS`` -- its own columns of ``metrics.csv`` (the keys of ``metrics`` beyond the driver's), with
  ``DIAGNOSTICS`` among them (the plasticity diagnostics it computes), and ``CURVES`` -- the columns its
  learning curve draws.

A new algorithm is one module and one line of :data:`ALGORITHMS`. Importing this table imports no JAX.
"""
from __future__ import annotations

import importlib
from types import ModuleType
from typing import Any, Callable, Protocol

# Name of an algorithm -> the module that trains it. GSPPO's ablations share its module (and its config).
ALGORITHMS: dict[str, str] = {
    "gsppo": "wta_jax.agents.gsppo",     # PPO + EHR (GRU memory) + NPE: the paper's algorithm
    "ppo": "wta_jax.agents.gsppo",       # ablation: neither
    "ppo-ehr": "wta_jax.agents.gsppo",   # ablation: the GRU memory only
    "ppo-npe": "wta_jax.agents.gsppo",   # ablation: NPE only
    "rainbow": "wta_jax.agents.rainbow",
    "sac": "wta_jax.agents.sac",
    "crossq": "wta_jax.agents.crossq",
}
ALGOS: tuple[str, ...] = tuple(ALGORITHMS)


class Algorithm(Protocol):
    """What the driver reads of an algorithm's module (see the module docstring)."""

    CONFIG: type
    METRICS: tuple[str, ...]
    DIAGNOSTICS: tuple[str, ...]
    CURVES: tuple[str, ...]

    def make_parts(self, config: Any, params: Any) -> tuple[Callable, Callable]: ...


def get(algo: str) -> ModuleType:
    """The module of an algorithm (:class:`Algorithm`)."""
    if algo not in ALGORITHMS:
        raise ValueError(f"unknown algo {algo!r}; choose one of {', '.join(ALGOS)}")
    return importlib.import_module(ALGORITHMS[algo])


def config_class(algo: str) -> type:
    """The configuration class of an algorithm."""
    return get(algo).CONFIG


def config_classes() -> tuple[type, ...]:
    """Every algorithm's configuration class once, in the table's order (``wta train`` offers their union)."""
    out: list[type] = []
    for algo in ALGOS:
        cls = config_class(algo)
        if cls not in out:
            out.append(cls)
    return tuple(out)
