"""Certified plans: a plan of one scenario with a proven lower bound on its optimum ``J*``.

Two encodings of the same cost work together within one time limit:

1. column generation over groups (:mod:`wta_jax.solvers.groups`): its Lagrangian bound is the tight one (the
   set-partitioning relaxation; on ``s1`` it is the optimum itself), and its columns, solved as a
   set-partitioning programme, give a plan;
2. the compact mixed-integer programme (:mod:`wta_jax.solvers.mip`), started from the best plan at hand (the
   caller's and the columns'), searches for better plans and proves optimality by branch and bound.

The bound reported is the larger of the two, lowered for floats (:func:`wta_jax.solvers.mip.lowered`); a plan
is proven optimal when its ``J`` is within :data:`wta_jax.solvers.mip.OPTIMAL_GAP` of it.
"""
from __future__ import annotations

import dataclasses
import time

import numpy as np

from wta_jax.params import Params
from wta_jax.solvers.groups import lagrangian_bound
from wta_jax.solvers.mip import OPTIMAL_GAP, lowered, solve_mip

# Shares of the time limit: column generation, then its set-partitioning plan; the compact programme has the rest.
BOUND_SHARE = 0.7
PLAN_SHARE = 0.1


@dataclasses.dataclass
class Certificate:
    """``target``, ``path [N]``: the best plan found (all reserve where none); ``found``: it is feasible;
    ``value``: its cost in the programme (float64, ``inf`` where none); ``bound``: proven lower bound on ``J*``
    (``inf`` where no plan is feasible, proven); ``seconds``; ``trace``: ``(seconds, best value, bound)``."""

    target: np.ndarray
    path: np.ndarray
    found: bool
    value: float
    bound: float
    seconds: float
    trace: list

    @property
    def infeasible(self) -> bool:
        return self.bound == np.inf

    def gap(self, J: float) -> float:
        """The certified gap ``J / bound - 1`` of a plan of cost ``J`` (``inf`` where the bound is not positive)."""
        return float(J / self.bound - 1.0) if self.bound > 0 else np.inf

    def optimal(self, J: float) -> bool:
        return self.gap(J) <= OPTIMAL_GAP


def _grids(d: dict) -> tuple:
    """Pricing's threshold grids, coarse to fine (the enumeration grows with the grid and the units): exact
    at last up to 25 units."""
    n = int(np.asarray(d["unit_mask"]).sum())
    return ((64, 16), (None, None)) if n <= 25 else ((32, 8), (64, 16), (128, 32))


def certify(d: dict, p: Params, time_limit: float = 30.0, starts: list | tuple = (), trace: bool = False
            ) -> Certificate:
    """A plan of one scenario (``d`` as :func:`wta_jax.solvers.exact.solve_exact` takes it) and a proven bound on
    its optimum, within about ``time_limit`` seconds. ``starts``: plans ``(target [N], path [N])`` already at
    hand; the result is never worse than the best feasible one of them."""
    t0 = time.perf_counter()
    n_all = len(np.asarray(d["unit_mask"]))
    seed = starts[0] if starts else None
    cg = lagrangian_bound(d, p, BOUND_SHARE * time_limit, seed, _grids(d), plan_seconds=PLAN_SHARE * time_limit)
    if cg is None:
        return Certificate(np.full(n_all, -1, np.int32), np.zeros(n_all, np.int32), False, np.inf, np.inf,
                           time.perf_counter() - t0, [])
    bound = lowered(cg.bound)
    points = [(s, np.inf, b) for s, b in cg.trace] if trace else []
    plans = list(starts) + ([(cg.target, cg.path)] if cg.target is not None else [])
    if cg.target is not None and cg.value <= bound * (1.0 + OPTIMAL_GAP):  # the columns' plan is proven optimal
        if trace:
            points.append((time.perf_counter() - t0, cg.value, cg.bound))
        return Certificate(cg.target, cg.path, True, cg.value, bound, time.perf_counter() - t0, points)
    left = time_limit - (time.perf_counter() - t0)
    res = solve_mip(d, p, max(left, 0.05), plans, trace, stop_at=bound * (1.0 + OPTIMAL_GAP))
    if res.infeasible:
        return Certificate(res.target, res.path, False, np.inf, np.inf, time.perf_counter() - t0, points)
    if trace:
        offset = time.perf_counter() - t0 - res.seconds
        points += [(offset + s, v, max(cg.bound, b)) for s, v, b in res.trace]
    return Certificate(res.target, res.path, res.found, res.objective, max(bound, res.bound),
                       time.perf_counter() - t0, points)
