"""The training driver behind ``wta train`` and ``wta sweep``: runs (seeds, or a grid's cells times seeds)
vmapped, placed over every device of every process (:func:`layout`), chunks of the jitted update scan with
progress lines, orbax checkpoints, resume, metrics CSV, learning curve, export; process 0 writes the files.

The compiled program is the algorithm's update (``make_parts`` of its module in :mod:`wta_jax.agents`),
scanned ``chunk`` updates at a time (the
whole training when ``chunk >= updates``); between chunks the driver prints progress and checkpoints. Every
chunk has the same length, so a run resumed from a checkpoint executes exactly the same programs on exactly
the same state as an uninterrupted one.
"""
from __future__ import annotations

import copy
import csv
import dataclasses
import functools
import io
import json
import os
import platform
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from wta_jax.env import EnvData
from wta_jax.io import atomic_write_text
from wta_jax.params import Params
from wta_jax.policy import export_policy
from wta_jax.agents import registry
from wta_jax.agents.base import CommonConfig

# The columns of every algorithm's metrics.csv; each algorithm adds its own (its module's METRICS).
BASE_COLUMNS = ("seed", "update", "env_steps", "episodes", "mean_return", "mean_final_J", "feasible_share",
                "normalised_reward")
INT_COLUMNS = ("seed", "update", "env_steps", "episodes")
# The runner fields that hold one entry per environment (sharded over devices); the rest is replicated.
ENV_FIELDS = {"env_state", "obs", "h", "last_done", "ep_return"}


def metric_columns(cfg: CommonConfig) -> tuple[str, ...]:
    return BASE_COLUMNS + tuple(registry.get(cfg.algo).METRICS)


def resolve_updates(cfg: CommonConfig, n_units: int, chunk: int) -> tuple[CommonConfig, int]:
    """``(cfg, chunk)`` with ``updates`` set from ``env_steps`` (when > 0): the fewest updates that reach at least
    ``env_steps`` environment steps per seed, in chunks of the longest length from ``chunk`` down to half of it
    that divides them (so that algorithms compared at equal steps get equal steps); where none does, the
    fewest whole chunks of ``chunk`` updates (a few more steps).

    Example: s2 (10 units) at 286,720 steps: 112 replay updates of 256 x 10 steps, in 14 chunks of 8
    (whole chunks of 10 would have run 120 updates, 307,200 steps)."""
    if cfg.env_steps <= 0:
        return cfg, chunk
    updates = max(1, -(-cfg.env_steps // cfg.env_steps_per_update(n_units)))
    if updates <= chunk:
        return dataclasses.replace(cfg, updates=updates), updates
    for length in range(chunk, (chunk + 1) // 2 - 1, -1):
        if updates % length == 0:
            return dataclasses.replace(cfg, updates=updates), length
    return dataclasses.replace(cfg, updates=chunk * -(-updates // chunk)), chunk


def source_commit() -> dict | None:
    """The git commit of the code that runs (``{"commit": sha, "modified": bool}``, modified: the package's
    tracked files, ``wta_jax/`` and ``preprocessing/``, changed since it; result files do not count), or None
    outside a git checkout (an installed wheel) or without git."""
    import subprocess

    package = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    code = [package, os.path.realpath(os.path.join(package, "preprocessing"))]
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=package, capture_output=True, text=True, timeout=10)
        if sha.returncode != 0:
            return None
        diff = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", *code], cwd=package,
                              capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return {"commit": sha.stdout.strip(), "modified": bool(diff.stdout.strip())}


def versions() -> dict[str, str]:
    import chex
    import flax
    import optax
    import orbax.checkpoint

    import jaxlib

    return {"python": platform.python_version(), "jax": jax.__version__, "jaxlib": jaxlib.__version__,
            "flax": flax.__version__,
            "optax": optax.__version__, "chex": chex.__version__, "orbax": orbax.checkpoint.__version__,
            "numpy": np.__version__, "devices": [str(d) for d in jax.devices()], "source": source_commit()}


def layout(runs: int) -> str:
    """How the runs' state lies on the devices (every device of every process): ``"one"`` (a single device),
    ``"runs"`` (whole runs a device: the runs' axis sharded, no traffic between devices; where the runs divide
    evenly over them) or ``"env"`` (each run's environment batch sharded over every device, parameters
    replicated)."""
    n = jax.device_count()
    return "one" if n == 1 else "runs" if runs % n == 0 else "env"


def _mesh() -> Mesh:
    return Mesh(np.asarray(jax.devices()), ("d",))


def _put(x, sharding):
    """``x`` placed as ``sharding`` says; a process-local array (every process holds the same whole value)
    becomes a global one of every process's devices."""
    if jax.process_count() > 1 and (not isinstance(x, jax.Array) or x.is_fully_addressable):
        x = np.asarray(x)  # each process contributes the shards of its own devices
        return jax.make_array_from_callback(x.shape, sharding, lambda index: x[index])
    return jax.device_put(x, sharding)


def replicate(tree):
    """Every array of ``tree`` on every device (as is on a single device)."""
    if jax.device_count() == 1:
        return tree
    sharding = NamedSharding(_mesh(), PartitionSpec())
    return jax.tree_util.tree_map(lambda x: _put(x, sharding), tree)


def shard_runner(runner, how: str):
    """A runner state (``[runs, ...]`` leaves) placed as :func:`layout` ``how`` says: by its runs' axis, or its
    environment fields (:data:`ENV_FIELDS`, ``[runs, envs, ...]``) by their environments with the rest
    replicated."""
    if how == "one":
        return runner
    mesh = _mesh()

    def spec(field: str) -> PartitionSpec:
        if how == "runs":
            return PartitionSpec("d")
        return PartitionSpec(None, "d") if field in ENV_FIELDS else PartitionSpec()

    fields = {f.name: getattr(runner, f.name) for f in dataclasses.fields(runner)}
    out = {k: jax.tree_util.tree_map(lambda x, s=NamedSharding(mesh, spec(k)): _put(x, s), v)
           for k, v in fields.items()}
    return type(runner)(**out)


def fetch(tree):
    """Host copies (NumPy) of arrays that may lie on other processes' devices: every process gets the whole."""
    if jax.process_count() == 1:
        return jax.device_get(tree)
    from jax.experimental import multihost_utils

    return multihost_utils.process_allgather(tree, tiled=True)


def with_values(cfg: CommonConfig, values: dict) -> CommonConfig:
    """``cfg`` with the fields of ``values`` set to them as they are (traced arrays included): the copy skips the
    config's checks, which compare Python numbers (the values were checked as numbers before they were traced)."""
    out = copy.copy(cfg)
    for name, value in values.items():
        object.__setattr__(out, name, value)
    return out


@functools.lru_cache(maxsize=8)
def programs(cfg: CommonConfig, params_model: Params, chunk: int, traced: tuple[str, ...] = ()):
    """The jitted ``init`` and ``chunk`` programs of a config (vmapped over runs), made once per process:
    an interrupted run resumed in the same process, or a sweep that repeats a config, compiles nothing anew.

    ``traced``: fields of ``cfg`` that are inputs of the programs rather than constants, one value a run
    (``values``, a dict of ``[runs]`` arrays, their first argument): one program trains every run of a
    hyperparameter grid (``wta sweep``). Without them the programs take ``(keys, data)`` and ``(runner, data)``."""
    algorithm = registry.get(cfg.algo)
    if not traced:  # the config's values are the programs' constants
        init, update = algorithm.make_parts(cfg, params_model)

        def run_plain(runner, data):
            return jax.lax.scan(lambda r, _: update(r, data), runner, None, chunk)

        return jax.jit(jax.vmap(init, (0, None))), jax.jit(jax.vmap(run_plain, (0, None)))

    def init_traced(values, key, data):
        return algorithm.make_parts(with_values(cfg, values), params_model)[0](key, data)

    def run_traced(values, runner, data):
        update = algorithm.make_parts(with_values(cfg, values), params_model)[1]
        return jax.lax.scan(lambda r, _: update(r, data), runner, None, chunk)

    return jax.jit(jax.vmap(init_traced, (0, 0, None))), jax.jit(jax.vmap(run_traced, (0, 0, None)))


def traceable(cfg: CommonConfig, params_model: Params, data: EnvData, names: tuple[str, ...]) -> tuple[str, ...]:
    """Those of the float fields ``names`` that the update's program can take as inputs: a field the
    algorithm's Python code branches on (``if cfg.imitation_coef > 0``) cannot be traced and is left out (a
    sweep compiles one program per value of it). Traces the programs (``jax.eval_shape``), compiles nothing."""
    def ok(fields: tuple[str, ...]) -> bool:
        init, run_chunk = programs.__wrapped__(cfg, params_model, 1, fields)
        values = {n: jnp.full((1,), getattr(cfg, n), jnp.float32) for n in fields}
        keys = jax.random.split(jax.random.PRNGKey(0), 1)
        try:
            runner = jax.eval_shape(init, values, keys, data)
            jax.eval_shape(run_chunk, values, runner, data)
        except (jax.errors.ConcretizationTypeError, jax.errors.TracerBoolConversionError,
                jax.errors.TracerIntegerConversionError, TypeError):  # TypeError: a traced value hashed
            return False
        return True

    names = tuple(names)
    if not names or ok(names):
        return names
    return tuple(n for n in names if ok((n,)))


class Trainer:
    """Train ``seeds`` independent runs of one config on one set, in one compiled program; with ``values``
    (field -> one value a cell), ``seeds`` runs of each cell of a grid, cell after cell along the runs' axis
    (run ``c * seeds + k``: cell ``c``, seed ``k``; every cell's seeds start from the keys of a plain run)."""

    def __init__(self, cfg: CommonConfig, params_model: Params, data: EnvData, seeds: int = 1, seed: int = 0,
                 chunk: int = 10, values: dict[str, tuple[float, ...]] | None = None):
        self.cfg, self.p, self.data, self.seeds, self.seed = cfg, params_model, data, seeds, seed
        self.chunk = max(1, min(chunk, cfg.updates))
        values = dict(values or {})
        self.cells = len(next(iter(values.values()))) if values else 1
        self.runs = self.cells * seeds
        # One value a run, as the programs take them: each cell's value repeated for its seeds.
        self.values = {k: jnp.repeat(jnp.asarray(v, jnp.float32), seeds) for k, v in sorted(values.items())}
        self._init, self._chunk = programs(cfg, params_model, self.chunk, tuple(self.values))
        self.layout = layout(self.runs)
        if self.layout == "env" and cfg.num_envs % jax.device_count():
            raise ValueError(f"num_envs {cfg.num_envs} must be a multiple of the {jax.device_count()} devices when "
                             f"the runs ({self.runs}) are not")
        self.data, self.values = replicate(data), replicate(self.values)

    def _args(self):
        return (self.values,) if self.values else ()

    def init(self):
        keys = jnp.tile(jax.random.split(jax.random.PRNGKey(self.seed), self.seeds), (self.cells, 1))
        return shard_runner(self._init(*self._args(), replicate(keys), self.data), self.layout)

    def run_chunk(self, runner) -> tuple[object, dict]:
        """One chunk of every run: ``(runner, metrics)``, the runner kept in its layout, ``metrics`` on the host
        (``[runs, chunk]`` arrays)."""
        runner, metrics = self._chunk(*self._args(), runner, self.data)
        return shard_runner(runner, self.layout), fetch(metrics)


def _normalised(last: list[dict]) -> str:
    """The progress line's normalised reward, where the set holds optima."""
    x = [r["normalised_reward"] for r in last if np.isfinite(r.get("normalised_reward", np.nan))]
    return f" | normalised reward {np.mean(x):.4f}" if x else ""


# --------------------------------------------------------------------------------------------- checkpoints
def _ckpt_manager(folder: str):
    import orbax.checkpoint as ocp

    return ocp.CheckpointManager(os.path.abspath(folder), options=ocp.CheckpointManagerOptions(max_to_keep=2))


def save_checkpoint(folder: str, step: int, runner) -> None:
    import orbax.checkpoint as ocp

    leaves = jax.tree_util.tree_leaves(runner)
    mgr = _ckpt_manager(folder)
    # One process: host copies (orbax writes NumPy arrays fastest). Several: each process writes the shards on
    # its devices (orbax's multi-process save; every process calls it).
    one = jax.process_count() == 1
    mgr.save(step, args=ocp.args.StandardSave({f"{i:05d}": np.asarray(x) if one else x
                                                for i, x in enumerate(leaves)}))
    mgr.wait_until_finished()
    mgr.close()


def checkpoint_steps(folder: str) -> list[int]:
    """The updates the checkpoints in ``folder`` were saved at, newest first."""
    if not os.path.isdir(folder):
        return []
    mgr = _ckpt_manager(folder)
    steps = sorted(mgr.all_steps(), reverse=True)
    mgr.close()
    return steps


def restore_latest(folder: str, like, stream=sys.stderr):
    """``(runner, step)`` from the newest readable checkpoint in ``folder``: one that cannot be read (a crash
    while it was written, a damaged disk) is named and the one before it taken. ``ValueError`` when none is."""
    errors = []
    for step in checkpoint_steps(folder):
        try:
            runner = restore_checkpoint(folder, step, like)
        except ValueError as exc:
            if "does not match this config" in str(exc):
                raise
            errors.append(f"update {step}: {exc}")
        except Exception as exc:  # orbax and tensorstore raise many kinds for damaged files
            errors.append(f"update {step}: {type(exc).__name__}: {str(exc)[:200]}")
        else:
            if errors:
                print(f"resume: the checkpoint at {errors[0]} is unreadable; going on from the one at update "
                      f"{step}", file=stream)
            return runner, step
        if len(errors) == 1:
            print(f"resume: the checkpoint at {errors[0]} is unreadable", file=stream)
    raise ValueError(f"--resume: no readable checkpoint in {folder} ({'; '.join(errors) or 'none saved'})")


class TrainingDiverged(ValueError):
    """A non-finite loss or parameter: the run stops, its last checkpoint is the last good state."""


def divergences(metrics: dict, params, columns: tuple[str, ...]) -> dict[int, str]:
    """The runs a chunk made non-finite, each with where, in words, ``{run}`` standing for the run's name: the
    first update whose loss (a ``*loss`` column of ``metrics``, ``[runs, chunk]``) is NaN or infinite, or its
    parameters (``[runs, ...]`` leaves) holding a non-finite value after the chunk."""
    out: dict[int, str] = {}
    for name in (c for c in columns if c.endswith("loss") and c in metrics):
        values = np.asarray(metrics[name])
        for s, u in np.argwhere(~np.isfinite(values)):
            out.setdefault(int(s), f"{name} is {values[s, u]} at update {int(np.asarray(metrics['update'])[s, u])} "
                                   "of {run}")
    finite = fetch([jnp.isfinite(x).reshape(x.shape[0], -1).all(axis=1) for x in jax.tree_util.tree_leaves(params)])
    if finite:
        for s in np.flatnonzero(~np.logical_and.reduce(finite)):
            out.setdefault(int(s), "the parameters of {run} are non-finite after update "
                                   f"{int(np.asarray(metrics['update']).max())}")
    return out


def divergence(metrics: dict, params, columns: tuple[str, ...]) -> str | None:
    """Where a chunk went non-finite, in words (``None`` where it did not): the first seed of
    :func:`divergences`."""
    bad = divergences(metrics, params, columns)
    if not bad:
        return None
    s = min(bad)
    return bad[s].format(run=f"seed {s}")


def restore_checkpoint(folder: str, step: int, like):
    import orbax.checkpoint as ocp

    leaves, treedef = jax.tree_util.tree_flatten(like)
    mgr = _ckpt_manager(folder)
    # Several processes: restored straight into ``like``'s placement, each process reading the shards of its
    # devices; one: as host arrays, placed as ``like`` is.
    one = jax.process_count() == 1
    abstract = {f"{i:05d}": jax.ShapeDtypeStruct(np.shape(x), x.dtype,
                                                 sharding=None if one else getattr(x, "sharding", None))
                for i, x in enumerate(leaves)}
    try:
        tree = mgr.restore(step, args=ocp.args.StandardRestore(abstract))
    except ValueError as exc:
        if "shape" in str(exc).lower():
            raise ValueError(f"checkpoint in {folder} does not match this config ({str(exc)[:200]})") from None
        raise
    finally:
        mgr.close()
    restored = [tree[f"{i:05d}"] for i in range(len(leaves))]
    for a, b in zip(restored, leaves):
        if a.shape != np.shape(b):
            raise ValueError(f"checkpoint in {folder} does not match this config (shape {a.shape} vs {np.shape(b)})")
    if one:
        restored = [jax.device_put(a, b.sharding) if isinstance(b, jax.Array) else jnp.asarray(a)
                    for a, b in zip(restored, leaves)]
    return jax.tree_util.tree_unflatten(treedef, restored)


# --------------------------------------------------------------------------------------------- the run
def with_params(current, new):
    """``new`` (one set of parameters) in the place of ``current`` (``[seeds, ...]``), after checking that it is
    the same network: the same tree and leaf shapes."""
    one = jax.tree_util.tree_map(lambda x: x[0], current)
    if jax.tree_util.tree_structure(one) != jax.tree_util.tree_structure(new):
        raise ValueError("--init: the parameters are of another network than this config's (their layers differ)")
    for a, b in zip(jax.tree_util.tree_leaves(one), jax.tree_util.tree_leaves(new)):
        if np.shape(a) != np.shape(b):
            raise ValueError(f"--init: the parameters are of another network than this config's (a layer of shape "
                             f"{np.shape(b)} where this config has {np.shape(a)}; check --hidden)")
    return jax.tree_util.tree_map(lambda a, b: jnp.broadcast_to(jnp.asarray(b, a.dtype), a.shape), current, new)


def _rows(metrics: dict, seeds: int, columns: tuple[str, ...]) -> list[dict]:
    m = {k: np.asarray(v) for k, v in metrics.items()}  # [seeds, chunk]
    out = []
    for u in range(m["update"].shape[1]):
        for s in range(seeds):
            out.append({"seed": s, **{k: (int(m[k][s, u]) if k in INT_COLUMNS else float(m[k][s, u]))
                                      for k in columns if k != "seed"}})
    return out


def _write_csv(path: str, rows: list[dict], columns: tuple[str, ...]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(columns))
    w.writeheader()
    w.writerows(rows)
    atomic_write_text(path, buf.getvalue())


def read_metrics(path: str) -> list[dict]:
    with open(path, encoding="utf-8") as fh:
        # A column a run's older rows lack (written empty on resume by a later version) reads as NaN.
        return [{k: (int(v) if k in INT_COLUMNS else float(v) if v != "" else float("nan")) for k, v in r.items()}
                for r in csv.DictReader(fh)]


def train_run(cfg: CommonConfig, params_model: Params, data: EnvData, out: str, seeds: int = 1, seed: int = 0,
              chunk: int = 10, resume: bool = False, record: dict | None = None, stream=sys.stderr,
              max_chunks: int | None = None, init_params=None, cells: dict[str, tuple[float, ...]] | None = None,
              cell_folders: tuple[str, ...] = ()) -> dict:
    """Train, checkpoint every ``chunk`` updates, and leave the run's files in ``out``. Returns a summary.

    ``max_chunks`` stops after that many chunks in this call, as an interruption would (``--resume`` goes on).
    ``init_params``: the exported parameters every seed starts from (the same network; the optimiser's state
    does not depend on the parameters' values, so it starts afresh as with a new network).
    ``cells`` (field -> one value a cell; fields :func:`traceable` accepts) trains ``seeds`` runs of every cell in
    the same program and writes cell ``c``'s run, as a plain run of its config would be written, to
    ``cell_folders[c]``; ``out`` then keeps the grid's checkpoint, record and metrics (its ``seed`` column is
    the run: ``c * seeds + k``).
    """
    n_units = data.scen.unit_type.shape[1]
    cfg, chunk = resolve_updates(cfg, n_units, max(1, min(chunk, cfg.updates)))
    trainer = Trainer(cfg, params_model, data, seeds, seed, chunk, values=cells)
    runs = trainer.runs
    if cells and len(cell_folders) != trainer.cells:
        raise ValueError(f"{trainer.cells} cells need as many folders, got {len(cell_folders)}")
    columns = metric_columns(cfg)
    if cfg.updates % trainer.chunk:  # before any work, not after all but the last chunk
        raise ValueError(f"updates ({cfg.updates}) must be a multiple of the chunk ({trainer.chunk})")
    primary = jax.process_index() == 0  # every process computes the same; the first writes the run's files
    stream = stream if primary else io.StringIO()

    def write_text(path: str, text: str) -> None:
        if primary:
            atomic_write_text(path, text)

    ckpt = os.path.join(out, "ckpt")
    meta = {"train_config": dataclasses.asdict(cfg), "params": params_model.to_dict(), "seeds": seeds,
            "seed": seed, "chunk": trainer.chunk, "versions": versions(), **(record or {}),
            "placement": {"processes": jax.process_count(), "devices": jax.device_count(),
                          "layout": trainer.layout}}
    if cells:
        meta["cells"] = {k: list(v) for k, v in sorted(cells.items())}
    config_path = os.path.join(out, "config.json")
    rows: list[dict] = []
    done_updates = 0
    before = 0.0  # wall seconds of the calls before a resume, up to the checkpoint it resumes from
    if resume:  # what can refuse a resume, before anything is compiled or written
        if not checkpoint_steps(ckpt):
            raise FileNotFoundError(f"--resume: no checkpoint in {ckpt}")
        with open(config_path, encoding="utf-8") as fh:
            old = json.load(fh)
        # A configuration field the recorded run lacks was added to the code after it was made, by code that
        # behaved as the field's default: it counts as that default.
        defaults = json.loads(json.dumps(dataclasses.asdict(type(cfg)(algo=cfg.algo))))
        old["train_config"] = {**{k: defaults[k] for k in defaults if k not in old.get("train_config", {})},
                               **old.get("train_config", {})}
        for key in ("train_config", "params", "seeds", "seed", "chunk", "cells"):
            if old.get(key) != json.loads(json.dumps(meta.get(key))):
                raise ValueError(f"--resume: the run in {out} was made with another {key}; start a new run instead")
    os.makedirs(out, exist_ok=True)
    runner = trainer.init()
    if init_params is not None:
        runner = shard_runner(runner.replace(params=with_params(runner.params, init_params)), trainer.layout)
    if resume:
        runner, step = restore_latest(ckpt, runner, stream)
        done_updates = step
        rows = [r for r in read_metrics(os.path.join(out, "metrics.csv")) if r["update"] <= step]
        elapsed = old.get("elapsed", {})
        if elapsed.get("update") == step:
            before = elapsed["seconds"]
        else:  # a run checkpointed before config.json kept its wall time: say what the total leaves out
            meta["seconds_before_resume_unknown"] = old.get("seconds_before_resume_unknown", []) + [step]
        meta["resumed_at"] = old.get("resumed_at", []) + [step]
        if "diverged" in old:
            meta["diverged"] = old["diverged"]
        print(f"resumed {out} at update {step}", file=stream)
    write_text(config_path, json.dumps(meta, indent=2) + "\n")
    steps_per_update = cfg.env_steps_per_update(n_units) * runs
    t_start = time.perf_counter()
    t_compile = None
    chunks_run = 0
    while done_updates < cfg.updates:
        if max_chunks is not None and chunks_run >= max_chunks:
            return {"updates": done_updates, "interrupted": True}
        t0 = time.perf_counter()
        runner, metrics = trainer.run_chunk(runner)
        jax.block_until_ready(metrics)
        dt = time.perf_counter() - t0
        if cells:  # a grid's runs are independent: a diverged cell is recorded, the others train on
            for r, where in divergences(metrics, runner.params, columns).items():
                if str(r) not in meta.setdefault("diverged", {}):
                    c = r // seeds
                    values = ", ".join(f"{k}={v[c]:g}" for k, v in sorted(cells.items()))
                    meta["diverged"][str(r)] = where = where.format(run=f"seed {r % seeds}")
                    print(f"cell {c} ({values}) diverged, the others train on: {where}", file=stream, flush=True)
        bad = None if cells else divergence(metrics, runner.params, columns)
        if bad:  # nothing of this chunk is kept: the checkpoint before it is the last good state
            where = (f"the last good checkpoint is update {done_updates} in {ckpt} (--resume goes on from it; "
                     f"a lower learning rate may avoid it)" if done_updates else "no update finished before it")
            meta["stopped"] = f"non-finite training: {bad}"
            write_text(config_path, json.dumps(meta, indent=2) + "\n")
            raise TrainingDiverged(f"training stopped in {out}: {bad}; {where}")
        if t_compile is None:
            t_compile = dt
        done_updates += trainer.chunk
        chunks_run += 1
        new = _rows(metrics, runs, columns)
        rows.extend(new)
        save_checkpoint(ckpt, done_updates, runner)
        if primary:
            _write_csv(os.path.join(out, "metrics.csv"), rows, columns)
        # The wall time up to this checkpoint, so that a resumed run's total counts every call's.
        meta["elapsed"] = {"update": done_updates, "seconds": before + time.perf_counter() - t_start}
        write_text(config_path, json.dumps(meta, indent=2) + "\n")
        last = [r for r in new if r["update"] == done_updates]
        rate = steps_per_update * trainer.chunk / dt
        left = (cfg.updates - done_updates) / trainer.chunk * dt
        print(f"update {done_updates}/{cfg.updates} | {rate:,.0f} env steps/s | mean return "
              f"{np.mean([r['mean_return'] for r in last]):.4f} | final J {np.mean([r['mean_final_J'] for r in last]):.4f}"
              f" | feasible {np.mean([r['feasible_share'] for r in last]):.1%}{_normalised(last)} | "
              f"{columns[len(BASE_COLUMNS)]} "
              f"{np.mean([r[columns[len(BASE_COLUMNS)]] for r in last]):.3g} | ETA {left / 60:.1f} min", file=stream,
              flush=True)
    seconds = before + time.perf_counter() - t_start
    params = fetch(runner.params)  # every process takes part in the gather
    if not cells:
        summary = finish_run(cfg, out, rows, params, seeds, seed, record, write=primary)
    else:  # each cell's run in its folder, as a plain run of the cell's config writes it
        summary = {"cells": []}
        for c, folder in enumerate(cell_folders):
            cell_cfg = dataclasses.replace(cfg, **{k: v[c] for k, v in cells.items()})
            own = [{**r, "seed": r["seed"] - c * seeds} for r in rows if r["seed"] // seeds == c]
            params_c = jax.tree_util.tree_map(lambda x, c=c: x[c * seeds:(c + 1) * seeds], params)
            cell_record = {**(record or {}), "grid": os.path.abspath(out), "cell": c}
            if primary:
                os.makedirs(folder, exist_ok=True)
                _write_csv(os.path.join(folder, "metrics.csv"), own, columns)
            cell = finish_run(cell_cfg, folder, own, params_c, seeds, seed, cell_record, write=primary)
            cell_meta = {**meta, "train_config": dataclasses.asdict(cell_cfg), **cell_record,
                         "summary": {**cell, "updates": cfg.updates,
                                     "env_steps": int(cfg.updates * cfg.env_steps_per_update(n_units)),
                                     "seconds": seconds, "first_chunk_seconds": t_compile,
                                     "shared_with_cells": trainer.cells}}
            for key in ("cells", "elapsed", "diverged"):
                cell_meta.pop(key, None)
            diverged = {str(int(r) - c * seeds): w for r, w in meta.get("diverged", {}).items()
                        if int(r) // seeds == c}
            if diverged:  # seed -> where it went non-finite
                cell_meta["diverged"] = diverged
            write_text(os.path.join(folder, "config.json"), json.dumps(cell_meta, indent=2) + "\n")
            summary["cells"].append(cell)
    summary.update({"updates": cfg.updates, "env_steps": int(cfg.updates * steps_per_update // runs),
                    "seconds": seconds, "first_chunk_seconds": t_compile})
    meta["summary"] = summary
    write_text(config_path, json.dumps(meta, indent=2) + "\n")
    return summary


def finish_run(cfg: CommonConfig, out: str, rows: list[dict], params, seeds: int, seed: int,
               record: dict | None, write: bool = True) -> dict:
    """A finished run's learning curve and diagnostics (seed 0) and its exports: ``params_seed{k}.msgpack`` of
    every seed and ``params.msgpack``, the seed with the lowest final J over the last tenth of the updates
    (``params``: ``[seeds, ...]`` leaves on the host). Returns ``best_seed`` and every seed's
    ``final_J_last_tenth``; writes nothing unless ``write``."""
    from wta_jax.render import render_curves, render_diagnostics

    tail = max(1, cfg.updates // 10)
    score = [float(np.mean([r["mean_final_J"] for r in rows if r["seed"] == s and r["update"] > cfg.updates - tail]))
             for s in range(seeds)]
    best = int(np.argmin(score))
    if not write:
        return {"best_seed": best, "final_J_last_tenth": score}
    columns = metric_columns(cfg)
    seed0 = [r for r in rows if r["seed"] == 0]
    known = any(np.isfinite(r.get("normalised_reward", np.nan)) for r in seed0)  # the set holds optima
    render_curves(seed0, os.path.join(out, "learning_curve.png"),
                  keys=tuple(registry.get(cfg.algo).CURVES) + (("normalised_reward",) if known else ()),
                  title=f"{cfg.algo}: per-update metrics (seed 0 of {seeds})")
    if "dormant_unit" in columns:
        render_diagnostics(seed0, os.path.join(out, "diagnostics.png"),
                           title=f"{cfg.algo}: plasticity diagnostics (seed 0 of {seeds})")
    for s in range(seeds):
        params_s = jax.tree_util.tree_map(lambda x: x[s], params)
        extra = {"seed_index": s, "seed": seed, **(record or {})}
        export_policy(os.path.join(out, f"params_seed{s}.msgpack"), cfg, params_s, extra)
        if s == best:
            export_policy(os.path.join(out, "params.msgpack"), cfg, params_s, extra)
    return {"best_seed": best, "final_J_last_tenth": score}
