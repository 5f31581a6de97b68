"""Certified plans: a plan of one scenario with a proven lower bound on its optimum ``J*``.

Branch and price over groups (:mod:`wta_jax.solvers.branch`): the cost separates over targets once the groups
are fixed, so ``J*`` is a set-partitioning optimum over (target, group) columns; column generation gives a
tight Lagrangian bound at every node, the root's columns solved as a set-partitioning programme give a plan,
and branching on (unit, target) pairs closes what the relaxation leaves. The compact programme
(:mod:`wta_jax.solvers.mip`, the other encoding of the same cost) was measured against it and gives far weaker
bounds (docs/measurements.md).

The bound reported is lowered for floats (:func:`lowered`); a plan is proven optimal when its ``J`` is within
:data:`OPTIMAL_GAP` of it.
"""
from __future__ import annotations

import dataclasses
import time

import numpy as np

from wta_jax.params import Params
from wta_jax.solvers.branch import branch_and_price

# The bound is lowered by this share of itself: the solvers' tolerances and the float32 evaluation of J.
BOUND_MARGIN = 2e-6
# A plan whose J is within this share of the bound is proven optimal.
OPTIMAL_GAP = 1e-5
PLAN_SHARE = 0.1  # share of the time limit for the root's set-partitioning plan
EXACT_UNITS = 25  # up to this many units pricing ends on the exact grid; above, on 128 x 32 thresholds


def lowered(bound: float) -> float:
    """A dual bound made safe for the float32 cost (:data:`BOUND_MARGIN`)."""
    return bound - BOUND_MARGIN * max(abs(bound), 1e-3)


@dataclasses.dataclass
class Certificate:
    """``target``, ``path [N]``: the best plan found (all reserve where none); ``found``: one was found;
    ``value``: its cost (float64, ``inf`` where none); ``bound``: proven lower bound on ``J*`` (``inf`` where no
    plan is feasible, proven); ``seconds``; ``nodes``: of the branch-and-price tree; ``trace``: ``(seconds,
    best value, bound)``."""

    target: np.ndarray
    path: np.ndarray
    found: bool
    value: float
    bound: float
    seconds: float
    nodes: int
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
    """Pricing's threshold grids, coarse to fine (the enumeration grows with the grid and the units)."""
    n = int(np.asarray(d["unit_mask"]).sum())
    return ((64, 16), (None, None)) if n <= EXACT_UNITS else ((32, 8), (64, 16), (128, 32))


def certify(d: dict, p: Params, time_limit: float = 30.0, starts: list | tuple = (), trace: bool = False
            ) -> Certificate:
    """A plan of one scenario (``d`` as :func:`wta_jax.solvers.exact.solve_exact` takes it) and a proven bound on
    its optimum, within about ``time_limit`` seconds. ``starts``: plans ``(target [N], path [N])`` already at
    hand; the result is never worse than the best feasible one of them (their groups keep their best paths)."""
    if p.z_min <= 0:
        raise ValueError(f"the certifying solver needs z_min > 0 (every target engaged); this set has z_min = "
                         f"{p.z_min}")
    t0 = time.perf_counter()
    n_all = len(np.asarray(d["unit_mask"]))
    none = np.full(n_all, -1, np.int32), np.zeros(n_all, np.int32)
    r = branch_and_price(d, p, time_limit, starts, _grids(d), plan_seconds=PLAN_SHARE * time_limit)
    seconds = time.perf_counter() - t0
    if r is None:  # a target no unit can reach
        return Certificate(*none, False, np.inf, np.inf, seconds, 0, [])
    bound = r.bound if r.bound == np.inf else lowered(r.bound)
    found = r.target is not None
    target, path = (r.target, r.path) if found else none
    return Certificate(target, path, found, r.value, bound, seconds, r.nodes, r.trace if trace else [])


def certified_plans(params: Params, env_data, target: np.ndarray, path: np.ndarray, bound: np.ndarray
                    ) -> list[dict]:
    """The plan file's entries of certified plans (``target``, ``path [S, N]``, ``bound [S]``): each plan with
    ``J``, ``bound`` (``None`` where none was proven), ``gap`` (``J / bound - 1``; ``None`` for an infeasible plan
    or no positive bound) and ``optimal``."""
    import math

    import jax.numpy as jnp

    from wta_jax.io import arrays_to_plans
    from wta_jax.model import cost_set

    fig = cost_set(env_data.scen, env_data.der, params, jnp.asarray(target), jnp.asarray(path))
    plans = arrays_to_plans(target, path)
    for plan, J, feasible, b in zip(plans, fig.J.tolist(), fig.feasible.tolist(), np.asarray(bound, float).tolist()):
        gap = J / b - 1.0 if feasible and math.isfinite(b) and b > 0 else None
        plan.update(J=J, bound=b if math.isfinite(b) else None, gap=gap,
                    optimal=gap is not None and gap <= OPTIMAL_GAP)
    return plans


def summary_line(records: list[dict]) -> str:
    """One line on a set's certificates: how many are proven optimal, and the mean certified gap."""
    gaps = [r["gap"] for r in records if r["gap"] is not None]
    mean = f"{np.mean(gaps):.3%}" if gaps else "-"
    return (f"highs: proven optimal {sum(r['optimal'] for r in records)} of {len(records)}; mean certified gap "
            f"{mean} (J / bound - 1, feasible plans)")
