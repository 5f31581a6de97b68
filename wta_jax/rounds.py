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


def while_time_left(step: Callable[[int, S], S], state: S, seconds: float | None, min_rounds: int = 1
                    ) -> tuple[S, int]:
    """Rounds of ``state = step(round, state)``: ``min_rounds`` of them, then, where ``seconds`` is given, more
    while the time left of ``seconds`` exceeds the last round's (so the total stays within ``seconds`` unless
    the first rounds alone exceed it). Returns ``(state, rounds)``. Each round must keep the best of what it
    was given, so the state only gets better."""
    t0 = time.perf_counter()
    rounds, last = 0, 0.0
    while rounds < min_rounds or (seconds is not None and seconds - (time.perf_counter() - t0) > last):
        r0 = time.perf_counter()
        state = jax.block_until_ready(step(rounds, state))
        rounds, last = rounds + 1, time.perf_counter() - r0
    return state, rounds
