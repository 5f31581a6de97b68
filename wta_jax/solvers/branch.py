"""Branch and price over groups: the column generation of :mod:`wta_jax.solvers.groups`, branched until the plan
is proven optimal or the time is up.

A node fixes some (unit, target) pairs: *forbidden* (the unit is not in that target's group) or *forced* (it is,
and so in no other group). Its pricing honours them (a forbidden unit is not eligible for the target, nor a
forced unit for any other target, and a forced unit is put into its target's group), and columns of the master
that break them are switched off, so the node's Lagrangian bound holds for every plan of the node. A node whose
relaxation sends every unit wholly to one target or none is a plan; otherwise it branches on the pair whose
share is nearest one half, forced first. Nodes are taken best bound first, so the least bound of the open
nodes is a proven bound on ``J*`` at every moment.
"""
from __future__ import annotations

import dataclasses
import heapq
import time

import numpy as np

from wta_jax.params import Params
from wta_jax.solvers.groups import _INF, Problem, group_cost, price, problem

_BIG = 1e6  # a price that puts a forced unit into its target's group wherever it fits


@dataclasses.dataclass
class TreeResult:
    """``bound``: proven lower bound on ``J*`` (not yet lowered for floats; ``inf``: no feasible plan);
    ``target``, ``path [N]`` and ``value``: the best plan found (``None``, ``inf`` where none); ``nodes``;
    ``trace``: ``(seconds, best value, bound)``; ``closed``: the tree was searched to the end and the bound
    meets the best plan (within the gap)."""

    bound: float
    target: np.ndarray | None
    path: np.ndarray | None
    value: float
    nodes: int
    seconds: float
    trace: list
    closed: bool


class _Master:
    """The restricted master in HiGHS: one row per target (``= 1``), one per unit (``<= 1``), an artificial
    column per target (cost 1e3, keeps every node's relaxation feasible) and the group columns."""

    def __init__(self, pr: Problem):
        import highspy

        self.hs = highspy
        self.pr = pr
        self.k = len(pr.targets)
        self.row_of_unit = {int(i): self.k + r for r, i in enumerate(pr.units)}
        h = self.h = highspy.Highs()
        h.setOptionValue("output_flag", False)
        h.setOptionValue("threads", 1)
        h.setOptionValue("random_seed", 0)
        empty = np.array([], np.int32), np.array([], np.int32), np.array([])
        inf = highspy.kHighsInf
        h.addRows(self.k, np.ones(self.k), np.ones(self.k), 0, *empty)
        nu = len(pr.units)
        h.addRows(nu, np.full(nu, -inf), np.ones(nu), 0, *empty)
        for r in range(self.k):
            h.addCol(1e3, 0.0, inf, 1, np.array([r], np.int32), np.array([1.0]))
        self.cols: list = []  # (target row, units array, paths, cost)
        self.seen: set = set()
        self.costs: dict = {}  # (target row, units) -> group_cost's (cost, paths), each group costed once

    def cost(self, r: int, units: np.ndarray) -> tuple[float, np.ndarray | None]:
        """:func:`wta_jax.solvers.groups.group_cost` of ``units`` at target row ``r`` (``inf`` for no units)."""
        key = (r, tuple(int(u) for u in units))
        if key not in self.costs:
            self.costs[key] = group_cost(self.pr, self.pr.targets[r], units) if len(units) else (_INF, None)
        return self.costs[key]

    def add(self, r: int, units: np.ndarray) -> bool:
        key = (r, tuple(int(u) for u in units))
        if key in self.seen:
            return False
        g, paths = self.cost(r, units)
        if not np.isfinite(g):
            return False
        self.seen.add(key)
        rows = np.array([r] + [self.row_of_unit[int(u)] for u in units], np.int32)
        self.h.addCol(g, 0.0, self.hs.kHighsInf, len(rows), rows, np.ones(len(rows)))
        self.cols.append((r, np.asarray(units), paths, g))
        return True

    def restrict(self, forbid: frozenset, force: frozenset) -> None:
        """Switch off the columns that break the node's pairs (``(unit, target row)``)."""
        if not self.cols:
            return
        forced_row = {i: r for i, r in force}
        ok = np.ones(len(self.cols), bool)
        for c, (r, units, _, _) in enumerate(self.cols):
            us = set(int(u) for u in units)
            if any((u, r) in forbid for u in us) or any(forced_row.get(u, r) != r for u in us) \
                    or any(rr == r and i not in us for i, rr in force):
                ok[c] = False
        idx = np.arange(self.k, self.k + len(self.cols), dtype=np.int32)
        self.h.changeColsBounds(len(idx), idx, np.zeros(len(idx)), np.where(ok, self.hs.kHighsInf, 0.0))

    def solve(self) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """``(value, unit prices pi [N] (<= 0), target prices mu [K], column values [C])``."""
        self.h.run()
        if self.h.getModelStatus() != self.hs.HighsModelStatus.kOptimal:
            raise RuntimeError(f"the master programme was not solved: {self.h.getModelStatus()}")
        sol = self.h.getSolution()
        duals = np.asarray(sol.row_dual)
        pi = np.zeros(self.pr.n)
        pi[self.pr.units] = np.minimum(duals[self.k:], 0.0)
        vals = np.asarray(sol.col_value)
        return float(self.h.getInfo().objective_function_value), pi, duals[:self.k], vals


def _price_node(pr: Problem, r: int, pi: np.ndarray, forbid: frozenset, force: frozenset, top: int
                ) -> tuple[float, list]:
    """Pricing of target row ``r`` under the node's pairs: ``min (g - pi(G))`` over the groups the node allows."""
    td = pr.targets[r]
    p2 = pi.copy()
    here = [i for i, rr in force if rr == r]
    for i, rr in forbid:
        if rr == r:
            p2[i] = -np.inf
    for i, rr in force:
        if rr != r:
            p2[i] = -np.inf
    p2[here] += _BIG
    v, groups = price(pr, td, p2, top)
    if here:
        if v > -_BIG * (len(here) - 0.5):
            return _INF, []  # no group holding every forced unit covers the target
        v += _BIG * len(here)
        groups = [g for g in groups if all(i in g for i in here)]
    return v, groups


def _node(master: _Master, phases: list, forbid, force, deadline: float, top: int = 4):
    """Column generation at one node: ``(bound, lp value, column values, finished)``."""
    master.restrict(forbid, force)
    best, phase = -_INF, 0
    while True:
        lp, pi, mu, vals = master.solve()
        total, added, complete = float(pi.sum()), 0, True
        for r in range(master.k):
            if time.perf_counter() > deadline:
                complete = False
                break
            v, groups = _price_node(phases[phase], r, pi, forbid, force, top)
            total += v
            for g in groups:
                if master.cost(r, g)[0] - pi[g].sum() - mu[r] < -1e-9:
                    added += master.add(r, g)
        if complete:
            best = max(best, total)
        if not complete:
            return best, lp, vals, False
        if not added:
            if phase + 1 == len(phases) or best >= lp - 1e-9 * max(1.0, abs(lp)):
                lp, _, _, vals = master.solve()
                return best, lp, vals, True
            phase += 1


def _master_plan(master: _Master, seconds: float):
    """The best plan of the master's columns, one per target, each unit at most once (a set-partitioning
    programme in HiGHS within ``seconds``): ``(value, target [N], path [N])`` or ``None``."""
    hs = master.hs
    if seconds <= 0 or not master.cols:
        return None
    h = hs.Highs()
    h.setOptionValue("output_flag", False)
    h.setOptionValue("threads", 1)
    h.setOptionValue("random_seed", 0)
    h.setOptionValue("time_limit", seconds)
    h.setOptionValue("mip_rel_gap", 1e-7)
    k, nu = master.k, len(master.pr.units)
    empty = np.array([], np.int32), np.array([], np.int32), np.array([])
    h.addRows(k, np.ones(k), np.ones(k), 0, *empty)
    h.addRows(nu, np.full(nu, -hs.kHighsInf), np.ones(nu), 0, *empty)
    for r, units, _, g in master.cols:
        rows = np.array([r] + [master.row_of_unit[int(u)] for u in units], np.int32)
        h.addCol(g, 0.0, 1.0, len(rows), rows, np.ones(len(rows)))
    n = len(master.cols)
    h.changeColsIntegrality(n, np.arange(n, dtype=np.int32), np.full(n, hs.HighsVarType.kInteger))
    h.run()
    if h.getInfo().primal_solution_status != hs.SolutionStatus.kSolutionStatusFeasible:
        return None
    lam = np.asarray(h.getSolution().col_value)
    target = np.full(master.pr.n, -1, np.int32)
    path = np.zeros(master.pr.n, np.int32)
    for (r, units, paths, _), v in zip(master.cols, lam):
        if v > 0.5:
            target[units] = master.pr.targets[r].j
            path[units] = paths
    return float(h.getInfo().objective_function_value), target, path


def branch_and_price(d: dict, p: Params, time_limit: float, starts: list | tuple = (),
                     grids: tuple = ((64, 16), (None, None)), gap: float = 2.5e-6,
                     plan_seconds: float = 0.0) -> TreeResult | None:
    """Search for ``time_limit`` seconds; ``starts``: plans ``(target [N], path [N])`` whose groups seed the
    master and the best of which is the first incumbent; ``plan_seconds``: then the root's columns are solved
    as a set-partitioning programme for a plan. A node within ``gap`` (relative) of the best plan is not
    searched (its bound still counts). ``None`` where some target has no allowed path."""
    t0 = time.perf_counter()
    deadline = t0 + time_limit
    phases = [problem(d, p, gc or 1 << 30, gw or 1 << 30) for gc, gw in grids]
    if phases[0] is None:
        return None
    pr = phases[-1]
    master = _Master(pr)
    row_of = {td.j: r for r, td in enumerate(pr.targets)}
    best_value, best_plan = _INF, None
    for t, _ in starts:  # each start's groups, with their best paths
        t = np.asarray(t)
        value, target, path = 0.0, np.full(pr.n, -1, np.int32), np.zeros(pr.n, np.int32)
        for j, r in row_of.items():
            units = np.flatnonzero(t == j)
            master.add(r, units)
            g, paths = master.cost(r, units)
            value += g
            if np.isfinite(g):
                target[units], path[units] = j, paths
        if np.isfinite(value) and value < best_value:
            best_value, best_plan = value, (target, path)
    trace: list = []
    heap = [(-_INF, 0, frozenset(), frozenset())]  # (parent bound, order, forbid, force)
    order, nodes = 1, 0
    set_aside = _INF  # the least bound of the nodes closed without a plan (pruned near the best, or stuck)
    while heap and time.perf_counter() < deadline:
        parent, _, forbid, force = heapq.heappop(heap)
        if parent >= best_value - gap * abs(best_value):
            set_aside = min(set_aside, parent)
            continue
        root = nodes == 0
        bound, lp, vals, done = _node(master, phases, forbid, force, deadline - (plan_seconds if root else 0.0))
        nodes += 1
        bound = max(bound, parent)
        if root and plan_seconds > 0:  # the root's columns as a set-partitioning programme: a plan (time kept)
            found = _master_plan(master, min(plan_seconds, deadline - time.perf_counter()))
            if found is not None and found[0] < best_value:
                best_value, best_plan = found[0], found[1:]
        if not done:
            heapq.heappush(heap, (bound, order, forbid, force))  # unfinished: still open, with what it proved
            break
        lam = vals[master.k:]
        if not np.isfinite(bound):
            continue  # no plan in this node
        if bound >= best_value - gap * abs(best_value):
            set_aside = min(set_aside, bound)
            continue
        if vals[:master.k].max(initial=0.0) > 1e-6:  # still leaning on an artificial column: cannot branch
            set_aside = min(set_aside, bound)
            continue
        share = {}
        for (r, units, _, _), v in zip(master.cols, lam):
            if v > 1e-9:
                for u in units:
                    share[(int(u), r)] = share.get((int(u), r), 0.0) + v
        frac = {pair: s for pair, s in share.items() if 1e-6 < s < 1 - 1e-6}
        if not frac:  # integral: a plan; the node's bound still counts (its pricing may be rounded)
            target = np.full(pr.n, -1, np.int32)
            path = np.zeros(pr.n, np.int32)
            value = 0.0
            for (r, units, paths, g), v in zip(master.cols, lam):
                if v > 0.5:
                    target[units] = pr.targets[r].j
                    path[units] = paths
                    value += g
            if value < best_value:
                best_value, best_plan = value, (target, path)
            set_aside = min(set_aside, bound)
            continue
        pair = min(frac, key=lambda x: abs(frac[x] - 0.5))
        heapq.heappush(heap, (bound, order, forbid, force | {pair}))
        heapq.heappush(heap, (bound, order + 1, forbid | {pair}, force))
        order += 2
        open_bound = min((h[0] for h in heap), default=best_value)
        trace.append((time.perf_counter() - t0, best_value, min(open_bound, set_aside, best_value)))
    bound = min(min((h[0] for h in heap), default=_INF), set_aside, best_value)  # inf: no node holds a plan
    trace.append((time.perf_counter() - t0, best_value, bound))
    t, q = best_plan if best_plan is not None else (None, None)
    return TreeResult(bound, t, q, best_value, nodes, time.perf_counter() - t0, trace,
                      closed=not heap and bound >= best_value - gap * abs(best_value))
