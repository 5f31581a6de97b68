"""XLA's compiled programs kept on disk between runs (JAX's persistent compilation cache).

Compiling is most of a short run's time on a CPU: ``wta plan`` of one small set spends ~25 s compiling the
guarded greedy rollout and well under a second running it. ``wta`` turns the cache on for every subcommand, in
``<WTA_CACHE_DIR>/xla`` (default ``~/.cache/wta-jax/xla``), so the second run of a program on a machine loads it
(tracing still runs). ``WTA_XLA_CACHE=0`` turns it off; a cache folder the user set for JAX
(``JAX_COMPILATION_CACHE_DIR``) is kept. A cached program is the same compiled code, so results do not change.
"""
from __future__ import annotations

import os

ENV = "WTA_XLA_CACHE"
MIN_COMPILE_SECONDS = 1.0  # programs that compile faster are not worth a file


def enable_compile_cache(folder: str | None = None) -> str | None:
    """Turn JAX's persistent compilation cache on; returns its folder, or ``None`` where it stays off
    (``WTA_XLA_CACHE=0``, or the folder cannot be made)."""
    import jax

    if os.environ.get(ENV, "1").strip().lower() in ("0", "", "no", "false", "off"):
        return None
    if jax.config.jax_compilation_cache_dir:  # the user's own choice
        return jax.config.jax_compilation_cache_dir
    if folder is None:
        from preprocessing.scenarios import default_cache_dir

        folder = os.path.join(default_cache_dir(), "xla")
    try:
        os.makedirs(folder, exist_ok=True)
    except OSError:
        return None  # a read-only home: compile as without the cache
    jax.config.update("jax_compilation_cache_dir", folder)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_SECONDS)
    return folder
