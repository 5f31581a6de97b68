"""Anytime rounds: run a search step again while its time budget lasts, keeping what it found.

Every time-limited method (sampling and multi-start in :mod:`wta_jax.plan`, polishing, ``local`` and ``ga`` in
:mod:`wta_jax.solvers`) is a loop of rounds, each of which keeps the best plan it was given; this is that loop.

Example:
    >>> best, rounds = while_time_left(lambda i, x: x + 1, 0, seconds=None, min_rounds=3)
    >>> best, rounds
    (3, 3)
"""
from __future__ import annotations

import time
from typing import Callable, TypeVar

import jax

S = TypeVar("S")


# The expected cost of a search's first round, as a multiple of the method's start (a greedy plan of the same
# sizes, compile included) just measured: where both compile afresh, or both load from the persistent cache,
# about 2 (measured 1.2-1.8 for local, ils and ga on s1 forces); where the start loaded from the cache and the
# search compiles afresh, about 7 (docs/measurements.md).
FIRST_ROUND_FACTOR = 2.0
COLD_ROUND_FACTOR = 7.0


def first_round_cost(start_seconds: float, start_key: str, round_key: str) -> float:
    """The expected cost of a first round named ``round_key`` after a start named ``start_key`` that took
    ``start_seconds`` (:func:`wta_jax.compile_cache.compiled_before` tells which loaded from the cache)."""
    from wta_jax.compile_cache import compiled_before

    warm_start, warm_round = compiled_before(start_key), compiled_before(round_key)
    factor = COLD_ROUND_FACTOR if warm_start and not warm_round else FIRST_ROUND_FACTOR
    return factor * start_seconds


def while_time_left(step: Callable[[int, S], S], state: S, seconds: float | None, min_rounds: int = 1,
                    deadline: float | None = None, first_cost: float = 0.0) -> tuple[S, int]:
    """Rounds of ``state = step(round, state)``: ``min_rounds`` of them, then, where ``seconds`` is given, more
    while the time left of ``seconds`` exceeds the last round's (so the total stays within ``seconds`` unless
    the first rounds alone exceed it). Returns ``(state, rounds)``. Each round must keep the best of what it
    was given, so the state only gets better.

    ``deadline`` (a ``time.perf_counter()`` reading) is a wall-clock promise instead: a round starts only while
    the time left before it exceeds the round's expected cost -- the last round's, or ``first_cost`` before the
    first (its compilation, which cannot be interrupted) -- so with ``min_rounds=0`` the rounds end by the
    deadline whenever the estimates hold."""
    t0 = time.perf_counter()
    rounds, last = 0, 0.0

    def more() -> bool:
        if rounds < min_rounds:
            return True
        if deadline is not None:
            return deadline - time.perf_counter() > (last if rounds else first_cost)
        return seconds is not None and seconds - (time.perf_counter() - t0) > last

    while more():
        r0 = time.perf_counter()
        state = jax.block_until_ready(step(rounds, state))
        rounds, last = rounds + 1, time.perf_counter() - r0
    return state, rounds
