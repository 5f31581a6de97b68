"""XLA's compiled programs kept on disk between runs (JAX's persistent compilation cache).

Compiling is most of a short run's time on a CPU. ``wta`` turns the cache on for every subcommand, in
``<WTA_CACHE_DIR>/xla`` (default ``~/.cache/wta-jax/xla``), so the second run of a program on a machine loads it
(tracing still runs). ``WTA_XLA_CACHE=0`` turns it off; a cache folder the user set for JAX
(``JAX_COMPILATION_CACHE_DIR``) is kept.
A cached program is the same compiled code, so results do not change.

It is set through JAX's environment variables, without importing JAX: ``wta prep`` draws scenarios in worker
processes only while JAX is not loaded.
"""
from __future__ import annotations

import os
import sys

ENV = "WTA_XLA_CACHE"
MIN_COMPILE_SECONDS = 1.0  # programs that compile faster are not worth a file


def enable_compile_cache(folder: str | None = None) -> str | None:
    """Turn JAX's persistent compilation cache on (for this process, the JAX it may import later and its
    subprocesses); returns its folder, or ``None`` where it stays off (``WTA_XLA_CACHE=0``, or the folder cannot
    be made)."""
    if os.environ.get(ENV, "1").strip().lower() in ("0", "", "no", "false", "off"):
        return None
    jax = sys.modules.get("jax")
    current = os.environ.get("JAX_COMPILATION_CACHE_DIR") or (jax.config.jax_compilation_cache_dir if jax else None)
    if current:  # the user's own choice
        return current
    if folder is None:
        from wta_jax.preprocessing.scenarios import default_cache_dir

        folder = os.path.join(default_cache_dir(), "xla")
    try:
        os.makedirs(folder, exist_ok=True)
    except OSError:
        return None  # a read-only home: compile as without the cache
    os.environ["JAX_COMPILATION_CACHE_DIR"] = folder
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", str(MIN_COMPILE_SECONDS))
    if jax is not None:  # already imported: its config has read the environment
        jax.config.update("jax_compilation_cache_dir", folder)
        jax.config.update("jax_persistent_cache_min_compile_time_secs",
                          float(os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"]))
    return folder


JOURNAL = "programs.txt"  # beside the compiled programs: one line per program key this machine has compiled


def _journal_path() -> str | None:
    folder = os.environ.get("JAX_COMPILATION_CACHE_DIR")
    if not folder or os.environ.get(ENV, "1").strip().lower() in ("0", "", "no", "false", "off"):
        return None
    return os.path.join(folder, JOURNAL)


def compiled_before(key: str) -> bool:
    """Whether a program named ``key`` (a method and its static sizes) was compiled on this machine with the
    cache on, so that compiling it again loads it from the cache: how :mod:`wta_jax.rounds`' callers expect
    a first round to cost little or a full compile. Never raises."""
    path = _journal_path()
    try:
        with open(path, encoding="utf-8") as fh:  # type: ignore[arg-type]
            return key in {line.strip() for line in fh}
    except (OSError, TypeError):
        return False


def note_compiled(key: str) -> None:
    """Record ``key`` in the journal of :func:`compiled_before` (appended; a lost line only costs a guess)."""
    path = _journal_path()
    if path is None or compiled_before(key):
        return
    try:
        with open(path, "a", encoding="utf-8") as fh:
            fh.write(key + "\n")
    except OSError:
        pass
