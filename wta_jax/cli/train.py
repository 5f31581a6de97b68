"""``wta train``: train an algorithm on scenario sets (prepared here, or given) and export its policy.

The options are the union of every algorithm's config fields (:mod:`wta_jax.agents.registry`); a run takes
its ``--algo``'s class and defaults, and an option of another algorithm is an error.
"""
from __future__ import annotations

import argparse
import dataclasses
import os

from wta_jax.agents.registry import config_class, config_classes
from wta_jax.config import _f, config_from_args

PARAMS = False  # whether it takes --param NAME=VALUE (model constants)
CALIBRATION_COUNT = 64  # validation scenarios of the temperature's calibration
CALIBRATION_SEED = 100_003  # their seed: --set-seed plus this, apart from the seeds the experiments hold out


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """What ``wta train`` and ``wta sweep`` share: the training sets, the seeds and the run folder."""

    family: str = _f("s1", "scenario family of the prepared training set; several, comma-separated (s1,s2,s3), "
                           "train on all sizes at once (padded to the largest, every update draws from all)")
    set: tuple[str, ...] = _f((), "training set(s) (.npz); several are padded to a common size and trained on "
                                  "together; default: prepare one per --family on --map")
    map: str | None = _f(None, "map for the prepared training set (default: the bundled map)")
    count: int = _f(1000, "scenarios in each prepared training set", low=1)
    set_seed: int = _f(0, "seed of the prepared training set")
    seeds: int = _f(1, "independent training seeds, vmapped in one program", low=1)
    seed: int = _f(0, "base random seed")
    out: str = _f("checkpoints/run", "run folder")
    resume: bool = _f(False, "continue from the last checkpoint in --out")
    chunk: int = _f(10, "updates per compiled chunk (progress line and checkpoint after each)", low=1)
    optima: str = _f("auto", "exact optima of the training scenarios, for the normalised_reward column of "
                             "metrics.csv: auto (solved once where the exact solver handles the set, cached "
                             "beside it as <set>.optima.npz), off (the column holds NaN)", ["auto", "off"])
    init: str | None = _f(None, "start from these exported parameters (a params.msgpack of the same algorithm and "
                                "network); the optimiser starts afresh")

    union_configs = staticmethod(config_classes)  # every algorithm's config fields are options too


@dataclasses.dataclass(frozen=True)
class Config(RunConfig):
    distributed: bool = _f(False, "call jax.distributed.initialize() first (multi-host; configured by env)")
    calibrate: bool = _f(True, "after a stochastic policy's training on sets prepared here, pick its sampling "
                               "temperature on 64 validation scenarios drawn like the first "
                               "family's set (seed --set-seed + 100003) and store it in params.msgpack "
                               "(wta calibrate does it for any set)")
    print_config: bool = _f(False, "print the algorithm's resolved training config as JSON (the form of "
                                   "config.json's train_config) and stop, before any set is made or loaded")


def algo_config(args: argparse.Namespace):
    """The training config of ``--algo`` from the command line: its class's defaults and the options given (an
    option of another algorithm is an error)."""
    algo = getattr(args, "algo", "gsppo")
    cls = config_class(algo)
    own = {f.name for f in dataclasses.fields(cls)}
    foreign = sorted(({f.name for c in config_classes() for f in dataclasses.fields(c)} - own) & set(vars(args)))
    if foreign:
        raise ValueError(f"--algo {algo} has no option {', '.join('--' + n.replace('_', '-') for n in foreign)}")
    return config_from_args(cls, args)


def training_sets(cfg: RunConfig, validation_count: int) -> tuple[list[str], dict, str | None]:
    """``(set paths, record, validation set)``: ``--set`` as given, or one set per ``--family`` prepared on
    ``--map`` into ``--out``, with ``validation_count`` validation scenarios (none for 0) drawn like the first
    family's at seed ``--set-seed + 100003``. Drawn before JAX's runtime starts: the workers are forked."""
    from wta_jax.training.pipeline import prepare_sets

    set_paths, record, validation = list(cfg.set), {}, None
    if not set_paths:
        set_paths, record["prepared_set"] = prepare_sets(cfg.family, cfg.count, cfg.set_seed, cfg.map, cfg.out)
        if validation_count:
            first = cfg.family.split(",")[0].strip()
            (validation,), _ = prepare_sets(first, validation_count, cfg.set_seed + CALIBRATION_SEED, cfg.map,
                                            cfg.out, prefix="valid")
    return set_paths, record, validation


def run(cfg: Config, args: argparse.Namespace) -> int:
    from wta_jax.training.pipeline import training_inputs

    train_cfg = algo_config(args)
    if cfg.print_config:
        import json

        print(json.dumps(dataclasses.asdict(train_cfg), indent=2))
        return 0
    set_paths, record, validation = training_sets(cfg, CALIBRATION_COUNT if cfg.calibrate and train_cfg.stochastic
                                                    else 0)
    import jax

    if cfg.distributed:
        jax.distributed.initialize()
    from wta_jax.training.driver import train_run

    params, env_data, inputs, init_params = training_inputs(train_cfg, set_paths, cfg.optima, cfg.init)
    record.update(inputs)
    summary = train_run(train_cfg, params, env_data, cfg.out, seeds=cfg.seeds, seed=cfg.seed, chunk=cfg.chunk,
                        resume=cfg.resume, record=record, init_params=init_params)
    print(f"trained {cfg.seeds} seed(s), {summary['env_steps']:,} env steps each in {summary['seconds']:.0f} s; "
          f"wrote {cfg.out}/params.msgpack (seed {summary['best_seed']}), metrics.csv, learning_curve.png")
    if validation is not None:
        from wta_jax.cli.calibrate import Config as CalibrateConfig, run as calibrate

        calibrate(CalibrateConfig(params=os.path.join(cfg.out, "params.msgpack"), set=validation), args)
    return 0
