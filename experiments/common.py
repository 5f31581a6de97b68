"""What every experiment shares: scenario sets made deterministically, ``wta train`` runs launched or reused, and
result files written whole or not at all.

* **Sets**: :func:`make_set` makes a set once from ``(family, count, seed, map, sizes)`` and the default model
  constants, names its file after them and reuses the file from then on; :func:`held_out_set` and
  :func:`validation_set` are the held-out and validation sets every study scores on (the bundled Helsinki map at
  seed 999, or Zug, a map never trained on; validation at seed 555, never a reported set).
* **Training runs**: :func:`train_run` runs ``wta train`` in a child process; a run folder that holds
  ``params.msgpack`` and ``config.json`` is a finished run and is reused, never trained again; one with a
  checkpoint (``ckpt/``) is resumed.
* **Results**: :func:`write_result` writes ``<folder>/<name>.json`` and ``.md`` atomically
  (:func:`wta_jax.io.atomic_write_text`).

Paths are resolved from this package's location, never from the working directory: results go to
``experiments/results`` (:data:`RESULTS`), sets to ``experiments/results/sets`` (:data:`SETS`, not in git).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Sequence

HERE = os.path.dirname(os.path.abspath(__file__))  # the experiments package
ROOT = os.path.dirname(HERE)  # the repository
RESULTS = os.path.join(HERE, "results")
SETS = os.path.join(RESULTS, "sets")
SECOND_MAP = os.path.join(ROOT, "tests", "data", "maps", "zug_bahnhof", "zug_bahnhof.shp")  # never trained on
AACHEN_MAP = os.path.join(ROOT, "tests", "data", "maps", "aachen_melaten", "aachen_melaten.shp")
DEFAULT_RUN = os.path.join(ROOT, "checkpoints", "default", "params.msgpack")  # the default `wta train` run's policy
HELD_OUT_MAPS = {"helsinki": None, "zug": SECOND_MAP}  # the held-out maps by name (None: the bundled map)


def rel(path: str) -> str:
    """``path`` relative to the repository (how result files name the files they used)."""
    return os.path.relpath(path, ROOT)


# --------------------------------------------------------------------------------------------- sets
def set_file(family: str, count: int, seed: int, folder: str | None = None, map_path: str | None = None,
             prefix: str = "", paths: int | None = None, units: int | None = None,
             targets: int | None = None) -> str:
    """The file :func:`make_set` makes for these arguments:
    ``<folder>/<prefix>_<family>[_N<units>][_K<targets>][_L<paths>]_<count>_<seed>.npz``, the prefix by default
    ``heldout`` on the bundled map and the map file's name otherwise.

    Example:
        >>> os.path.basename(set_file("s1", 256, 999))
        'heldout_s1_256_999.npz'
        >>> os.path.basename(set_file("s1", 2, 999, prefix="timing", paths=3))
        'timing_s1_L3_2_999.npz'
    """
    tag = prefix or ("heldout" if map_path is None else os.path.splitext(os.path.basename(map_path))[0])
    sizes = "".join(f"_{k}{v}" for k, v in (("N", units), ("K", targets), ("L", paths)) if v is not None)
    return os.path.join(folder or SETS, f"{tag}_{family}{sizes}_{count}_{seed}.npz")


def make_set(family: str, count: int, seed: int, folder: str | None = None, map_path: str | None = None,
             prefix: str = "", paths: int | None = None, units: int | None = None, targets: int | None = None,
             in_process: bool = False, timed: bool = False) -> str:
    """A scenario set: ``count`` scenarios of ``family`` drawn with ``seed`` on ``map_path`` (default: the bundled
    map) with the default model constants, made once in ``folder`` (default :data:`SETS`; the file
    :func:`set_file` names) and then reused; ``paths``, ``units``, ``targets``: the family's sizes overridden
    (``wta prep``'s options). The same arguments always give the same scenarios.

    Made in a child process with a worker per core (forking workers must not happen in a process running JAX),
    or, ``in_process`` (tiny sets: no child to start), here with one worker. ``timed`` (Tables 4-5): made by one
    worker in a child process that also writes ``<set>.prep.json``, the seconds of loading the map and of
    preprocessing one scenario (remade where that record is missing)."""
    out = set_file(family, count, seed, folder, map_path, prefix, paths, units, targets)
    if os.path.exists(out) and not (timed and not os.path.exists(prep_record(out))):
        return out
    os.makedirs(os.path.dirname(out), exist_ok=True)
    args = (out, family, count, seed, map_path, paths, units, targets)
    if in_process and not timed:
        _write_set(*args, workers=1)
    else:
        workers = "1" if timed else "os.cpu_count() or 1"
        code = ("import os\nfrom experiments.common import _write_set\n"
                f"_write_set(*{args!r}, workers={workers}, timed={timed!r})\n")
        subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)  # cwd: `experiments` importable
    return out


def prep_record(set_path: str) -> str:
    """The preprocessing times of a set made with ``timed`` (:func:`make_set`)."""
    return set_path[:-4] + ".prep.json"


def _write_set(out: str, family: str, count: int, seed: int, map_path: str | None, paths: int | None,
               units: int | None, targets: int | None, workers: int, timed: bool = False) -> None:
    """:func:`make_set`'s work, in whichever process it runs."""
    from wta_jax.io import atomic_write_text
    from wta_jax.params import Params
    from wta_jax.preprocessing.scenarios import generate_set, load_map, write_set

    p = Params().to_dict()
    t0 = time.perf_counter()
    ctx = load_map(map_path, p)
    t1 = time.perf_counter()
    scenarios = generate_set(ctx, family, count, seed, p, paths=paths, units=units, targets=targets,
                             workers=workers, progress=workers > 1 and not timed)
    t2 = time.perf_counter()
    write_set(out, scenarios)
    if timed:
        atomic_write_text(prep_record(out), json.dumps({"load_map": t1 - t0, "per_scenario": (t2 - t1) / count}))


def held_out_set(family: str, where: str, count: int, seed: int = 999, folder: str | None = None) -> str:
    """A held-out set of ``family`` (:func:`make_set`): ``where = "helsinki"``, the bundled map
    (``heldout_<family>_<count>_<seed>.npz``), or ``"zug"``, a map no policy trains on (``zug_...``)."""
    if where not in HELD_OUT_MAPS:
        raise ValueError(f"unknown held-out map {where!r}; choose {' or '.join(HELD_OUT_MAPS)}")
    return make_set(family, count, seed, folder, HELD_OUT_MAPS[where], prefix="heldout" if where == "helsinki"
                    else where)


def validation_set(family: str, count: int, seed: int = 555, folder: str | None = None) -> str:
    """A validation set of ``family`` on the bundled map (``valid_<family>_<count>_<seed>.npz``): what a study
    chooses on (a temperature, a budget, the best step), never a set it reports."""
    return make_set(family, count, seed, folder, prefix="valid")


def training_set(family: str, count: int = 1000, seed: int = 0, folder: str | None = None) -> str:
    """A training set of ``family`` on the bundled map (``train_<family>_<count>_<seed>.npz``; the 1,000-scenario
    sets at seed 0 are those the baselines, the imitation and the paper's full budget train on)."""
    return make_set(family, count, seed, folder, prefix="train")


def load_data(set_path: str):
    """``(params, EnvData)`` of a set file."""
    from wta_jax.env import make_env_data
    from wta_jax.io import load_set, set_params
    from wta_jax.model import scenarios_from_set

    d = load_set(set_path)
    p = set_params(d)
    return p, make_env_data(scenarios_from_set(d), p)


def load(set_path: str):
    """``(params, EnvData, exact SolveResult)`` of a set file."""
    from wta_jax.solvers import solve

    p, data = load_data(set_path)
    return p, data, solve("exact", p, data)


def timed(fn):
    """``(result, seconds)`` of the second of two calls of ``fn()`` (the first compiles)."""
    import jax

    jax.block_until_ready(fn())
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn())
    return out, time.perf_counter() - t0


# --------------------------------------------------------------------------------------------- training runs
class MissingRun(RuntimeError):
    """A training run a script needs is not on disk while training is off (:data:`TRAINING`)."""


TRAINING = {"allowed": True}  # ``python -m experiments rescore`` turns it off: a missing run is an error


def finished(out: str) -> bool:
    """Whether ``out`` holds a finished ``wta train`` run (its exported policy and its record)."""
    return all(os.path.exists(os.path.join(out, f)) for f in ("params.msgpack", "config.json"))


def train_run(out: str, algo: str, sets: str | Sequence[str], options: Sequence[str] = (),
              label: str | None = None) -> str:
    """``wta train --algo ALGO --set SETS OPTIONS --out OUT`` in a child process (``python -m wta_jax.cli``, this
    interpreter), and ``out``. A finished run (:func:`finished`) is reused, never trained again; a run with a
    checkpoint (``<out>/ckpt``) is resumed. ``label`` names the run in what is printed (default ``algo``)."""
    if finished(out):
        print(f"{label or algo}: run exists in {rel(out)}", flush=True)
        return out
    if not TRAINING["allowed"]:
        raise MissingRun(f"{label or algo}: no finished run in {rel(out)} (training is off)")
    sets = [sets] if isinstance(sets, str) else list(sets)
    resume = ["--resume"] if os.path.isdir(os.path.join(out, "ckpt")) else []
    cmd = [sys.executable, "-m", "wta_jax.cli", "train", "--algo", algo, "--set", *sets, *options, "--out", out,
           *resume]
    print("wta " + " ".join(cmd[3:]), flush=True)
    subprocess.run(cmd, check=True, cwd=ROOT)
    return out


def run_record(out: str) -> dict:
    """A finished run's folder (relative to the repository), wall time, env steps and updates, its full training
    config and the commit it was trained at (its ``config.json``; ``source`` None where the run predates that
    record)."""
    with open(os.path.join(out, "config.json"), encoding="utf-8") as fh:
        record = json.load(fh)
    summary = record["summary"]
    return {"folder": rel(out), "seconds": summary["seconds"], "env_steps": summary["env_steps"],
            "updates": summary["updates"], "seeds": record.get("seeds"), "train_config": record["train_config"],
            "source": record.get("versions", {}).get("source")}


# --------------------------------------------------------------------------------------------- result files
def write_json(path: str, doc, indent: int | None = 2, compact: bool = False) -> None:
    """``doc`` as JSON in ``path``, written whole or not at all: indented by ``indent`` (None: one line),
    ``compact`` one line without spaces (long per-update series)."""
    from wta_jax.io import atomic_write_text

    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    text = json.dumps(doc, separators=(",", ":")) if compact else json.dumps(doc, indent=indent)
    atomic_write_text(path, text + "\n")


def write_result(folder: str, name: str, doc: dict, markdown: str | None = None, started: float | None = None,
                 indent: int | None = 2, compact: bool = False, echo: bool = True) -> None:
    """``<folder>/<name>.json`` (``doc``) and, given ``markdown``, ``<folder>/<name>.md``, each written whole or not
    at all; ``started`` (``time.perf_counter()`` at the script's start) records the script's wall time as
    ``script_seconds``; ``indent`` and ``compact`` as :func:`write_json`; ``echo`` prints the Markdown."""
    from wta_jax.io import atomic_write_text

    if started is not None:
        doc["script_seconds"] = time.perf_counter() - started
    write_json(os.path.join(folder, f"{name}.json"), doc, indent, compact)
    if markdown is not None:
        atomic_write_text(os.path.join(folder, f"{name}.md"), markdown.rstrip() + "\n")
        if echo:
            print(markdown, flush=True)


def command(name: str, argv: Sequence[str] | None) -> str:
    """The command line that reran a study: ``python -m experiments NAME ARGS`` (``argv``: the arguments given,
    None for the process's own)."""
    import shlex

    args = list(sys.argv[1:] if argv is None else argv)
    return " ".join(["python -m experiments", name, *map(shlex.quote, args)])
