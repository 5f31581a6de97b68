"""The compact programme: the cost of docs/model.md section 4 as one mixed-integer linear programme (HiGHS).

At every integer point the programme's objective is ``J`` of the plan (plus ``lam V = 0``: only feasible plans
are admitted), so the least value over the programme is ``J*`` and the solver's dual bound is a proven lower
bound on it. Variables of one scenario (real units ``i``, real targets ``j``):

- ``x[i,j,k]`` binary: unit ``i`` goes to ``j`` by path ``k``, for the allowed paths that are not worse in
  ``c``, ``web`` and ``w = b2 m / M0 + b4 de / De0`` at once than another path of the same pair (such a path can
  be swapped for the better one without raising the cost or losing coverage, so dropping it is exact).
  ``y[i,j] = sum_k x[i,j,k]``; ``raw_j = sum_i Z_i y[i,j]``.
- ``t_j``, the group time, with ``t_j (1 + bz_gain bznum_j) >= sum_k c[i,j,k] x[i,j,k]`` for every ``i``: the
  product ``t_j bznum_j`` is ``sum_b u[b,j]`` over the support units ``b``, with ``u <= t_j`` and
  ``u <= tmax_j y[b,j]`` (exact at integer ``y``; only upper limits are needed since ``t_j`` is minimised).
- ``R[h,j] <= raw_j``, ``R[h,j] <= z_max Zs_j y[h,j]`` for the logistics units ``h`` (``raw_j hqnum_j`` is
  ``sum_h R``) and ``Q[c,j]`` for the command units ``c`` (``raw_j zhnum_j gain_j`` is ``sum_c Q``), with
  ``Q <= raw_j``, ``Q <= z_max Zs_j y[c,j]`` and, for every path option ``o = (i, j, k)``,
  ``Q <= (1 - web_o) raw_j + web_o z_max Zs_j (1 - x_o)``: the gain ``1 - max web`` of the group. A larger
  ``F_j`` only helps (coverage, remaining firepower), so upper limits make each product exact at its best.
- ``F_j = raw_j + hq_gain sum_h R + zh_gain sum_c Q``, with ``F_j >= z_min Zs_j`` and ``raw_j <= z_max Zs_j``;
  the excess ``max(0, F_j - Zs_j)`` is ``F_j - Zs_j`` when ``z_min >= 1`` (every feasible plan), else a variable
  ``E_j`` with an on/off binary.

Objective: ``b1 sum_j t_j / T0 + sum x w + b3 (sum_j raw_j - eta sum_j E_j) / S0`` (section 4's separation).
Valid cuts: every target is engaged, ``raw_j`` is at least ``z_min Zs_j`` over the largest gain factor, and
``t_j`` at least its cheapest path's time over the largest divisor.

The programme's numbers are the set's float32 quantities in float64; the reported ``J`` of a plan is always
:func:`wta_jax.model.cost`'s. The bound is lowered as the certifying solver's is
(:data:`wta_jax.solvers.certify.BOUND_MARGIN`), and a plan within its ``OPTIMAL_GAP`` counts as proven optimal. Its bounds are far weaker than branch and
price over groups (docs/measurements.md), so the certifying solver does not use it; it is the cross-check.
"""
from __future__ import annotations

import dataclasses
import time

import numpy as np

from wta_jax.model import FEASIBLE_TOL
from wta_jax.params import BZ, HQ, ZH, Params
from wta_jax.solvers.certify import OPTIMAL_GAP, lowered
from wta_jax.solvers.exact import _pareto



@dataclasses.dataclass(frozen=True)
class Model:
    """One scenario's programme: ``min cost . v + offset`` over ``lower <= v <= upper``, ``row_lower <= A v <=
    row_upper``, ``v[integral]`` integer. ``x_unit``, ``x_target``, ``x_path [O]``: the option of each of the
    first ``O`` columns (the ``x``); ``t_col [K]``, ``u_cols``, ``r_cols``, ``q_cols``: the other columns."""

    cost: np.ndarray  # [V]
    lower: np.ndarray  # [V]
    upper: np.ndarray  # [V]
    integral: np.ndarray  # [V] bool
    A_start: np.ndarray  # [V + 1] column starts (compressed sparse columns)
    A_index: np.ndarray  # [nnz] row of each entry
    A_value: np.ndarray  # [nnz]
    row_lower: np.ndarray  # [R]
    row_upper: np.ndarray  # [R]
    offset: float
    x_unit: np.ndarray  # [O]
    x_target: np.ndarray  # [O]
    x_path: np.ndarray  # [O]
    t_col: np.ndarray  # [K] column of t_j (-1 for a padded target)
    u_cols: dict  # (b, j) -> column
    r_cols: dict  # (h, j) -> column
    q_cols: dict  # (c, j) -> column
    e_cols: dict  # j -> (E column, on/off column), only when z_min < 1

    @property
    def num_cols(self) -> int:
        return len(self.cost)

    @property
    def num_rows(self) -> int:
        return len(self.row_lower)


class _Builder:
    """Columns and rows, gathered as lists, then packed into compressed sparse columns."""

    def __init__(self):
        self.cost, self.lower, self.upper, self.integral = [], [], [], []
        self.entries = []  # (row, col, value)
        self.row_lower, self.row_upper = [], []

    def col(self, cost: float, lower: float, upper: float, integral: bool = False) -> int:
        self.cost.append(cost)
        self.lower.append(lower)
        self.upper.append(upper)
        self.integral.append(integral)
        return len(self.cost) - 1

    def row(self, terms: list[tuple[int, float]], lower: float = -np.inf, upper: float = np.inf) -> None:
        r = len(self.row_lower)
        self.entries.extend((r, c, v) for c, v in terms if v != 0.0)
        self.row_lower.append(lower)
        self.row_upper.append(upper)

    def matrix(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The rows as compressed sparse columns, entries of one (row, column) summed."""
        from scipy.sparse import coo_matrix

        e = np.asarray(self.entries, np.float64).reshape(-1, 3)
        a = coo_matrix((e[:, 2], (e[:, 0].astype(np.int64), e[:, 1].astype(np.int64))),
                       shape=(len(self.row_lower), len(self.cost))).tocsc()
        a.sum_duplicates()
        a.sort_indices()
        return a.indptr.astype(np.int64), a.indices.astype(np.int64), a.data


def build(d: dict, p: Params) -> Model | None:
    """The programme of one scenario (``d`` as :func:`wta_jax.solvers.exact.solve_exact` takes it), or ``None``
    where a real target has no allowed path from any unit (no plan is feasible)."""
    umask = np.asarray(d["unit_mask"], bool)
    tmask = np.asarray(d["target_mask"], bool)
    units, targets = np.flatnonzero(umask), np.flatnonzero(tmask)
    b1, b2, b3, b4 = (float(b) for b in p.beta)
    T0, M0, De0, S0 = (float(d[x]) for x in ("T0", "M0", "De0", "S0"))
    ut = np.asarray(d["unit_type"])
    Z = np.asarray(d["Z"], np.float64)
    zs = np.asarray(d["target_fp"], np.float64)
    c = np.asarray(d["c"], np.float64)
    web = np.asarray(d["web"], np.float64)
    w = b2 * np.asarray(d["m"], np.float64) / M0 + b4 * np.asarray(d["de"], np.float64) / De0
    allowed = np.asarray(d["allowed"], bool)
    excess_linear = p.z_min >= 1.0  # every feasible plan has F_j >= Zs_j

    B = _Builder()
    xu, xt, xq = [], [], []
    by_pair: dict[tuple[int, int], list[int]] = {}
    for i in units:
        for j in targets:
            q = np.flatnonzero(allowed[i, j])
            if q.size:
                q = q[_pareto(c[i, j, q], web[i, j, q], w[i, j, q])]
            for k in q:
                raw_cost = b3 * Z[i] / S0 * (1.0 - (p.eta if excess_linear else 0.0))
                by_pair.setdefault((int(i), int(j)), []).append(
                    B.col(w[i, j, k] + raw_cost, 0.0, 1.0, True))
                xu.append(i), xt.append(j), xq.append(k)
    xu, xt, xq = (np.asarray(a, np.int64) for a in (xu, xt, xq))
    offset = 0.0
    t_col = np.full(len(tmask), -1, np.int64)
    u_cols, r_cols, q_cols, e_cols = {}, {}, {}, {}
    for i in units:  # one plan per unit
        cols = [col for (ii, _), cs in by_pair.items() if ii == i for col in cs]
        if cols:
            B.row([(col, 1.0) for col in cols], upper=1.0)
    for j in targets:
        pairs = {i: by_pair[(int(i), int(j))] for i in units if (int(i), int(j)) in by_pair}
        if not pairs:
            return None
        opts = [(i, col) for i, cs in pairs.items() for col in cs]
        cap = p.z_max * zs[j]
        raw = [(col, Z[i]) for i, col in opts]
        tmax = max(c[xu[col], j, xq[col]] for _, col in opts)
        tmin = min(c[xu[col], j, xq[col]] for _, col in opts)
        n_of = {t: sum(1 for i in pairs if ut[i] == t) for t in (ZH, HQ, BZ)}
        t_col[j] = B.col(b1 / T0, tmin / (1.0 + p.bz_gain * n_of[BZ]), tmax)
        ex = -b3 * p.eta / S0 if excess_linear else 0.0  # cost of a unit of F_j beyond raw_j
        for i, cs in pairs.items():
            y = [(col, 1.0) for col in cs]
            if ut[i] == BZ:
                u = u_cols[(int(i), int(j))] = B.col(0.0, 0.0, tmax)
                B.row([(u, 1.0), (t_col[j], -1.0)], upper=0.0)
                B.row([(u, 1.0)] + [(col, -tmax) for col, _ in y], upper=0.0)
            if ut[i] == HQ:
                r = r_cols[(int(i), int(j))] = B.col(ex * p.hq_gain, 0.0, cap)
                B.row([(r, 1.0)] + [(col, -v) for col, v in raw], upper=0.0)
                B.row([(r, 1.0)] + [(col, -cap) for col, _ in y], upper=0.0)
            if ut[i] == ZH:
                qc = q_cols[(int(i), int(j))] = B.col(ex * p.zh_gain, 0.0, cap)
                B.row([(qc, 1.0)] + [(col, -v) for col, v in raw], upper=0.0)
                B.row([(qc, 1.0)] + [(col, -cap) for col, _ in y], upper=0.0)
                for _, o in opts:
                    wo = web[xu[o], j, xq[o]]
                    if wo > 0.0:
                        B.row([(qc, 1.0)] + [(col, -(1.0 - wo) * v) for col, v in raw] + [(o, wo * cap)],
                              upper=wo * cap)
        for i, cs in pairs.items():  # t_j (1 + bz_gain bznum_j) >= c of unit i's path
            B.row([(t_col[j], 1.0)] + [(u, p.bz_gain) for (b, jj), u in u_cols.items() if jj == j]
                  + [(col, -c[i, j, xq[col]]) for col in cs], lower=0.0)
        F = raw + [(r, p.hq_gain) for (h, jj), r in r_cols.items() if jj == j] \
            + [(qc, p.zh_gain) for (h, jj), qc in q_cols.items() if jj == j]
        B.row(F, lower=(p.z_min - FEASIBLE_TOL) * zs[j])  # coverage, to the scorer's tolerance
        B.row(raw, upper=(p.z_max + FEASIBLE_TOL) * zs[j])  # no more raw force than z_max Zs_j
        B.row([(col, 1.0) for _, col in opts], lower=1.0)  # cut: every target is engaged
        most = 1.0 + p.hq_gain * n_of[HQ] + p.zh_gain * n_of[ZH]
        B.row(raw, lower=(p.z_min - FEASIBLE_TOL) * zs[j] / most)  # cut: F_j <= raw_j (largest gain factor)
        if excess_linear:
            offset += b3 * p.eta * zs[j] / S0
        else:
            f_most = cap * most
            e = B.col(-b3 * p.eta / S0, 0.0, max(f_most - zs[j], 0.0))
            on = B.col(0.0, 0.0, 1.0, True)
            e_cols[int(j)] = (e, on)
            B.row([(e, 1.0)] + [(col, -v) for col, v in F] + [(on, zs[j])], upper=0.0)
            B.row([(e, 1.0), (on, -max(f_most - zs[j], 0.0))], upper=0.0)
    start, index, value = B.matrix()
    return Model(np.asarray(B.cost), np.asarray(B.lower), np.asarray(B.upper), np.asarray(B.integral, bool),
                 start, index, value, np.asarray(B.row_lower), np.asarray(B.row_upper), offset, xu, xt, xq,
                 t_col, u_cols, r_cols, q_cols, e_cols)


def plan_values(model: Model, d: dict, p: Params, target: np.ndarray, path: np.ndarray) -> np.ndarray | None:
    """The programme's column values of a plan (``target``, ``path [N]``), for a warm start; ``None`` where the
    plan uses an option the programme does not have (a path not allowed, or dominated)."""
    v = np.zeros(model.num_cols)
    col_of = {(int(u), int(t), int(q)): o for o, (u, t, q) in
              enumerate(zip(model.x_unit, model.x_target, model.x_path))}
    web = np.asarray(d["web"], np.float64)
    c = np.asarray(d["c"], np.float64)
    Z = np.asarray(d["Z"], np.float64)
    ut = np.asarray(d["unit_type"])
    zs = np.asarray(d["target_fp"], np.float64)
    for i, (j, q) in enumerate(zip(np.asarray(target), np.asarray(path))):
        if j >= 0:
            o = col_of.get((i, int(j), int(q)))
            if o is None:
                return None
            v[o] = 1.0
    for j in np.flatnonzero(model.t_col >= 0):
        group = np.flatnonzero(np.asarray(target) == j)
        if not group.size:
            return None
        raw = float(Z[group].sum())
        t = max(c[i, j, path[i]] for i in group) / (1.0 + p.bz_gain * int((ut[group] == BZ).sum()))
        gain = 1.0 - max(web[i, j, path[i]] for i in group)
        v[model.t_col[j]] = t
        for (i, jj), col in model.u_cols.items():
            if jj == j:
                v[col] = t if i in group else 0.0
        for (i, jj), col in model.r_cols.items():
            if jj == j:
                v[col] = raw if i in group else 0.0
        for (i, jj), col in model.q_cols.items():
            if jj == j:
                v[col] = raw * gain if i in group else 0.0
        if j in model.e_cols:
            e, on = model.e_cols[j]
            f = raw * (1.0 + p.hq_gain * int((ut[group] == HQ).sum()) + p.zh_gain * gain * int((ut[group] == ZH).sum()))
            v[e], v[on] = max(0.0, f - zs[j]), float(f > zs[j])
    return v


@dataclasses.dataclass
class MipResult:
    """One scenario's outcome. ``target``, ``path [N]`` (all reserve where no plan was found), ``found``: a plan
    satisfying the programme was found; ``bound``: the proven lower bound on ``J*`` (already lowered by
    :data:`BOUND_MARGIN`; ``inf`` where the programme is proven infeasible); ``infeasible``: proven to have no
    feasible plan; ``objective``: the programme's value of the plan; ``seconds``; ``nodes``: of the search."""

    target: np.ndarray
    path: np.ndarray
    found: bool
    bound: float
    infeasible: bool
    objective: float
    seconds: float
    nodes: int


def solve_mip(d: dict, p: Params, time_limit: float = 30.0, starts: list | tuple = ()) -> MipResult:
    """Solve one scenario's programme with HiGHS within ``time_limit`` seconds (building it included).

    ``starts``: plans ``(target [N], path [N])`` to begin from (any method's); the best of them the programme
    admits is the first incumbent, so the bound certifies that plan at least.
    """
    import highspy

    t0 = time.perf_counter()
    n_all = len(np.asarray(d["unit_mask"]))
    none = np.full(n_all, -1, np.int32), np.zeros(n_all, np.int32)
    model = build(d, p)
    if model is None:
        return MipResult(*none, False, np.inf, True, np.inf, time.perf_counter() - t0, 0)
    h = highspy.Highs()
    h.setOptionValue("output_flag", False)
    h.setOptionValue("threads", 1)
    h.setOptionValue("mip_rel_gap", OPTIMAL_GAP / 10)
    h.setOptionValue("mip_abs_gap", 1e-9)
    h.setOptionValue("random_seed", 0)
    lp = highspy.HighsLp()
    lp.num_col_, lp.num_row_ = model.num_cols, model.num_rows
    lp.col_cost_, lp.col_lower_, lp.col_upper_ = model.cost, model.lower, model.upper
    lp.row_lower_, lp.row_upper_ = model.row_lower, model.row_upper
    lp.offset_ = model.offset
    lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
    lp.a_matrix_.start_, lp.a_matrix_.index_, lp.a_matrix_.value_ = model.A_start, model.A_index, model.A_value
    lp.integrality_ = [highspy.HighsVarType.kInteger if b else highspy.HighsVarType.kContinuous
                       for b in model.integral]
    if h.passModel(lp) != highspy.HighsStatus.kOk:
        raise RuntimeError("HiGHS rejected the programme")
    best_start, best_value = None, np.inf
    for plan in starts:
        v = plan_values(model, d, p, *plan)
        if v is not None and satisfies(model, v):
            value = float(model.cost @ v + model.offset)
            if value < best_value:
                best_start, best_value = v, value
    if best_start is not None:
        sol = highspy.HighsSolution()
        sol.col_value = best_start.tolist()
        sol.value_valid = True
        h.setSolution(sol)
    h.setOptionValue("time_limit", max(1e-3, time_limit - (time.perf_counter() - t0)))
    h.run()
    info = h.getInfo()
    status = h.getModelStatus()
    infeasible = status == highspy.HighsModelStatus.kInfeasible
    found = info.primal_solution_status == highspy.SolutionStatus.kSolutionStatusFeasible
    seconds = time.perf_counter() - t0
    if infeasible:
        return MipResult(*none, False, np.inf, True, np.inf, seconds, int(info.mip_node_count))
    bound = lowered(float(info.mip_dual_bound))
    target, path = none
    objective = np.inf
    if found:
        vals = np.asarray(h.getSolution().col_value)[:len(model.x_unit)]
        on = vals > 0.5
        target = target.copy()
        path = path.copy()
        target[model.x_unit[on]] = model.x_target[on]
        path[model.x_unit[on]] = model.x_path[on]
        objective = float(info.objective_function_value)
    return MipResult(target, path, found, bound, False, objective, seconds, int(info.mip_node_count))


def satisfies(model: Model, v: np.ndarray, tol: float = 1e-7) -> bool:
    """Whether column values ``v`` meet every row and column limit of ``model`` (to ``tol``)."""
    from scipy.sparse import csc_matrix

    a = csc_matrix((model.A_value, model.A_index, model.A_start), shape=(model.num_rows, model.num_cols))
    r = a @ v
    return bool(np.all(r >= model.row_lower - tol) and np.all(r <= model.row_upper + tol)
                and np.all(v >= model.lower - tol) and np.all(v <= model.upper + tol))
