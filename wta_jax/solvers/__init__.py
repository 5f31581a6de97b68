"""Solvers: ``exact``, ``ga``, ``greedy``, ``highs``, ``ils``, ``local``, ``random``. One entry point,
:func:`solve`.

Every solver returns one plan per scenario (``target [S, N]``, ``path [S, N]``); the heuristics return a
feasible plan whenever they find one, ``exact`` returns the optimum or marks the scenario as having none, and
``highs`` (:mod:`wta_jax.solvers.certify`, any size) returns its best plan with a proven lower bound on the
optimum.
"""
from __future__ import annotations

import dataclasses
import time
import zipfile
import zlib

import jax
import jax.numpy as jnp
import numpy as np

from wta_jax.env import EnvData
from wta_jax.io import file_sha256
from wta_jax.model import cost_set
from wta_jax.params import Params
from wta_jax.compile_cache import note_compiled
from wta_jax.rounds import first_round_cost, while_time_left
from wta_jax.solvers.exact import MAX_UNITS, TooLargeError, solve_exact

METHODS = ("exact", "ga", "greedy", "highs", "ils", "local", "random")
CERTIFY_SECONDS = 30.0  # highs: the default time per scenario


@dataclasses.dataclass
class SolveResult:
    target: np.ndarray  # [S, N] int32, -1 reserve
    path: np.ndarray  # [S, N] int32
    found: np.ndarray  # [S] bool: exact found a feasible plan / heuristic plan is feasible
    seconds_per_scenario: float
    optimum: np.ndarray | None = None  # [S] J* from exact (inf where none)
    bound: np.ndarray | None = None  # [S] highs: proven lower bound on J* (inf: proven to have no feasible plan)


def _numpy_scenario(data: EnvData, s: int) -> dict:
    out = {f.name: np.asarray(getattr(data.der, f.name)[s]) for f in dataclasses.fields(data.der)}
    for name in ("unit_type", "target_fp", "unit_mask", "target_mask"):
        out[name] = np.asarray(getattr(data.scen, name)[s])
    return out


def solve(method: str, p: Params, data: EnvData, seed: int = 0, time_limit: float | None = None,
          samples: int = 1, chains: int = 32, steps: int = 2000, population: int = 128,
          generations: int = 200, batch: int = 256, progress: str | None = None, kicks: int = 32,
          wall_clock: bool = False, starts: tuple[np.ndarray, np.ndarray] | None = None) -> SolveResult:
    """Solve every scenario of ``data`` with ``method``.

    The heuristics start from the myopic greedy plan (repaired): ``local`` anneals (``chains`` x ``steps``, then
    descent), ``ils`` runs iterated descent (``chains`` x ``kicks``), ``ga`` evolves a population.
    ``time_limit`` (seconds per scenario) bounds them: ``local``, ``ils`` and ``ga`` run in rounds, each
    from the best plans so far, while the batch's time left exceeds the last round's
    (:func:`wta_jax.rounds.while_time_left`); at least one round. ``progress``: a label for a progress bar on
    stderr (scenarios solved, rate, ETA), shown once solving has run for a few seconds (default: none).

    ``wall_clock=True`` makes ``time_limit`` a promise on the wall time, compilation included: each batch's
    budget (``time_limit`` times its scenarios) counts from the batch's start, its greedy start plan included,
    and a round of the search starts only where it is expected to end in time
    (:func:`wta_jax.rounds.while_time_left`'s ``deadline``), so a budget shorter than the first round's
    compilation gives the greedy start plan. The command line runs so.
    """
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    s_count = data.num_scenarios
    t0 = time.perf_counter()
    bar = None
    if progress:
        from wta_jax.preprocessing.progress import Progress

        bar = Progress(s_count, progress, unit="scen", delay=3.0)
    if method == "exact":
        n_real = int(np.asarray(data.scen.unit_mask).sum(axis=1).max())
        if n_real > MAX_UNITS:
            raise TooLargeError(f"exact handles at most {MAX_UNITS} units; this set has {n_real}. Use --method local")
        n = data.scen.unit_type.shape[1]
        target = np.full((s_count, n), -1, np.int32)
        path = np.zeros((s_count, n), np.int32)
        found = np.zeros(s_count, bool)
        opt = np.full(s_count, np.inf)
        for s in range(s_count):
            res = solve_exact(_numpy_scenario(data, s), p)
            if res is not None:
                target[s], path[s], opt[s] = res
                found[s] = True
            if bar is not None:
                bar.update()
        return SolveResult(target, path, found, (time.perf_counter() - t0) / s_count, opt)
    if method == "highs":
        return _certify_set(p, data, time_limit or CERTIFY_SECONDS, starts, bar, t0)
    from wta_jax.solvers.ga import ga_set
    from wta_jax.solvers.search import greedy_set, iterated_set, local_set, random_set

    key = jax.random.PRNGKey(seed)
    ts, qs = [], []
    compiled = False  # whether the search's round has run once (compiled) in this call
    for start in range(0, s_count, batch):
        idx = jnp.arange(start, min(start + batch, s_count))
        budget = None if time_limit is None else time_limit * idx.shape[0]
        b0 = time.perf_counter()
        key, k1 = jax.random.split(key)
        if method == "random":
            t, q = random_set(p, data, idx, k1, samples)
        else:
            t, q = greedy_set(p, data, idx, True)
            if method in ("local", "ils", "ga"):
                def search(_, state):
                    t, q, key = state
                    key, k2 = jax.random.split(key)
                    if method == "local":
                        return (*local_set(p, data, idx, t, q, k2, chains, steps), key)
                    if method == "ils":
                        return (*iterated_set(p, data, idx, t, q, k2, chains, kicks), key)
                    return (*ga_set(p, data, idx, t, q, k2, population, generations), key)

                if wall_clock and budget is not None:
                    g = time.perf_counter() - b0  # the greedy start, compile included
                    sizes = f"{tuple(data.scen.path_valid.shape[1:])}x{int(idx.shape[0])}"
                    start_key = f"greedy:{sizes}"
                    round_key = f"{method}:{sizes}:{chains}:{steps}:{kicks}:{population}:{generations}"
                    (t, q, key), rounds = while_time_left(
                        search, (t, q, key), None, min_rounds=0, deadline=b0 + budget,
                        first_cost=0.0 if compiled else first_round_cost(g, start_key, round_key))
                    note_compiled(start_key)
                    if rounds:
                        note_compiled(round_key)
                    compiled = compiled or rounds > 0
                else:
                    (t, q, key), _ = while_time_left(search, (t, q, key), budget)
        ts.append(np.asarray(t))
        qs.append(np.asarray(q))
        if bar is not None:
            bar.update(int(idx.shape[0]))
    target, path = np.concatenate(ts), np.concatenate(qs)
    fig = cost_set(data.scen, data.der, p, jnp.asarray(target), jnp.asarray(path))
    return SolveResult(target, path, np.asarray(fig.feasible), (time.perf_counter() - t0) / s_count)


def _certify_set(p: Params, data: EnvData, seconds: float, starts, bar, t0: float) -> SolveResult:
    from wta_jax.solvers.certify import certify
    from wta_jax.solvers.search import greedy_set

    s_count = data.num_scenarios
    gt, gq = (np.asarray(a) for a in greedy_set(p, data, jnp.arange(s_count), True))
    target = np.full(gt.shape, -1, np.int32)
    path = np.zeros(gt.shape, np.int32)
    bound = np.full(s_count, -np.inf)
    for s in range(s_count):
        plans = ([(np.asarray(starts[0][s]), np.asarray(starts[1][s]))] if starts is not None else []) + [(gt[s], gq[s])]
        c = certify(_numpy_scenario(data, s), p, seconds, plans)
        target[s], path[s], bound[s] = c.target, c.path, c.bound
        if not c.found and starts is not None:  # keep the caller's plan rather than none
            target[s], path[s] = plans[0]
        if bar is not None:
            bar.update()
    fig = cost_set(data.scen, data.der, p, jnp.asarray(target), jnp.asarray(path))
    return SolveResult(target, path, np.asarray(fig.feasible), (time.perf_counter() - t0) / s_count, bound=bound)


def _cache_path(set_path: str) -> str:
    import os

    return os.path.splitext(set_path)[0] + ".optima.npz"


def _exact_cache(set_path: str, digest: str, keys: tuple[str, ...]) -> dict | None:
    """The arrays ``keys`` of the set's ``<set>.optima.npz`` where it belongs to this set file (``digest``) and
    holds them all; else ``None``."""
    import os

    cache = _cache_path(set_path)
    if not os.path.exists(cache):
        return None
    try:
        with np.load(cache, allow_pickle=False) as z:
            if str(z["set_sha256"]) == digest and all(k in z.files for k in keys):
                return {k: z[k] for k in keys}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, zlib.error):
        pass  # unreadable or foreign: solve anew and overwrite
    return None


def set_plans(set_path: str, progress: bool = True) -> dict | None:
    """The exact solver's plans of every scenario of the set file ``set_path``: ``target``, ``path [S, N]``,
    ``found [S]`` and ``J_opt [S]`` (NaN where no plan is feasible), or ``None`` where the set is beyond the
    exact solver (more than ``MAX_UNITS`` units).

    Computed once and cached beside the set as ``<set>.optima.npz``, keyed by the set file's SHA-256 (a set
    rewritten under the same name is solved anew); the cache is written to a temporary file, then renamed.
    """
    return _set_plans(set_path, file_sha256(set_path), progress)


def _set_plans(set_path: str, digest: str, progress: bool) -> dict | None:
    import io as _io
    import os

    from wta_jax.env import make_env_data
    from wta_jax.io import atomic_write_bytes, load_set, set_params
    from wta_jax.model import scenarios_from_set

    cached = _exact_cache(set_path, digest, ("target", "path", "found", "J_opt"))
    if cached is not None:
        return {**cached, "J_opt": cached["J_opt"].astype(np.float32)}
    d = load_set(set_path)
    p = set_params(d)
    try:
        res = solve("exact", p, make_env_data(scenarios_from_set(d), p),
                    progress=f"exact optima of {os.path.basename(set_path)}" if progress else None)
    except TooLargeError:
        return None
    plans = {"target": res.target, "path": res.path, "found": res.found,
             "J_opt": np.where(res.found, res.optimum, np.nan).astype(np.float32)}
    buf = _io.BytesIO()
    np.savez(buf, **plans, set_sha256=np.asarray(digest))
    atomic_write_bytes(_cache_path(set_path), buf.getvalue())
    return plans


def set_optima(set_path: str, progress: bool = True) -> np.ndarray | None:
    """The exact optimum ``J* [S]`` of every scenario of the set file ``set_path`` (NaN where none is feasible),
    or ``None`` where the set is beyond the exact solver: :func:`set_plans`'s ``J_opt``, from the same cache (a
    cache holding the optima only, as earlier versions wrote, is read as it is)."""
    digest = file_sha256(set_path)
    cached = _exact_cache(set_path, digest, ("J_opt",))
    if cached is not None:
        return cached["J_opt"].astype(np.float32)
    plans = _set_plans(set_path, digest, progress)
    return None if plans is None else plans["J_opt"]
