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
    distributed: bool = _f(False, "train over several processes (hosts) on JAX's distributed runtime, the "
                                  "coordinator and this process's place found from the cluster (Slurm, Open "
                                  "MPI, ...: jax.distributed.initialize()); implied by --coordinator")
    coordinator: str | None = _f(None, "HOST:PORT of process 0's coordinator: train over --num-processes "
                                       "processes, each started with the same options and its --process-id "
                                       "(docs/design.md, 'Past one machine')")
    num_processes: int | None = _f(None, "processes of a --coordinator run", low=1)
    process_id: int | None = _f(None, "this process's index in a --coordinator run (0 writes the run's files)",
                                low=0)
    max_chunks: int | None = _f(None, "stop after this many chunks in this call, checkpointed (a job with a time "
                                      "limit; --resume goes on)", low=1)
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


def check_processes(cfg: Config) -> None:
    """The multi-process options consistent, before any work: a ``ValueError`` naming the problem otherwise."""
    given = [cfg.num_processes is not None, cfg.process_id is not None]
    if cfg.coordinator is None:
        if any(given):
            raise ValueError("--num-processes and --process-id go with --coordinator HOST:PORT")
        return
    if not all(given):
        raise ValueError("--coordinator needs --num-processes and --process-id")
    if cfg.process_id >= cfg.num_processes:
        raise ValueError(f"--process-id {cfg.process_id} must be below --num-processes {cfg.num_processes}")
    host, _, port = cfg.coordinator.rpartition(":")
    if not host or not port.isdigit():
        raise ValueError(f"--coordinator must be HOST:PORT, got {cfg.coordinator!r}")


def start_processes(cfg: Config) -> None:
    """Join JAX's distributed runtime where the run spans several processes (before anything touches a device):
    ``--coordinator`` with ``--num-processes`` and ``--process-id``, or ``--distributed`` (found from the
    cluster's environment: Slurm, Open MPI, ...)."""
    if cfg.coordinator is None and not cfg.distributed:
        return
    import jax

    if cfg.coordinator is None:
        jax.distributed.initialize()
    else:
        jax.distributed.initialize(coordinator_address=cfg.coordinator, num_processes=cfg.num_processes,
                                   process_id=cfg.process_id)


def run(cfg: Config, args: argparse.Namespace) -> int:
    from wta_jax.training.pipeline import training_inputs

    train_cfg = algo_config(args)
    check_processes(cfg)
    if cfg.print_config:
        import json

        print(json.dumps(dataclasses.asdict(train_cfg), indent=2))
        return 0
    set_paths, record, validation = training_sets(cfg, CALIBRATION_COUNT if cfg.calibrate and train_cfg.stochastic
                                                    else 0)
    start_processes(cfg)
    from wta_jax.training.driver import train_run

    params, env_data, inputs, init_params = training_inputs(train_cfg, set_paths, cfg.optima, cfg.init)
    record.update(inputs)
    summary = train_run(train_cfg, params, env_data, cfg.out, seeds=cfg.seeds, seed=cfg.seed, chunk=cfg.chunk,
                        resume=cfg.resume, record=record, init_params=init_params, max_chunks=cfg.max_chunks)
    import jax

    if jax.process_index() == 0:  # process 0 writes, reports and calibrates; the others wait for it
        report(cfg, summary, validation, args)
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices("wta train: done")
    return 0


def report(cfg: Config, summary: dict, validation: str | None, args: argparse.Namespace) -> None:
    """The run's last lines, and the sampling temperature's calibration on ``validation`` (where given)."""
    if summary.get("interrupted"):
        print(f"stopped after {cfg.max_chunks} chunk(s) at update {summary['updates']}; --resume goes on")
        return
    print(f"trained {cfg.seeds} seed(s), {summary['env_steps']:,} env steps each in {summary['seconds']:.0f} s; "
          f"wrote {cfg.out}/params.msgpack (seed {summary['best_seed']}), metrics.csv, learning_curve.png")
    if validation is not None:
        from wta_jax.cli.calibrate import Config as CalibrateConfig, run as calibrate

        calibrate(CalibrateConfig(params=os.path.join(cfg.out, "params.msgpack"), set=validation), args)
