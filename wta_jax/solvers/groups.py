"""Groups as columns: the exact cost of a group, and pricing, for the column generation over groups
(:mod:`wta_jax.solvers.branch`).

Once the groups are fixed the cost separates (docs/model.md section 4): ``J = sum_j g_j(G_j)``. So ``J*`` is the
optimum of a set-partitioning programme over columns ``(j, G)`` (target ``j`` engaged by group ``G``, cost
``g_j(G)`` with the group's best paths): one column per target, each unit in at most one. Its linear relaxation
is solved by column generation, and every round gives a Lagrangian bound that holds whatever the duals: with
unit prices ``pi_i <= 0``,

    J* >= sum_i pi_i + sum_j min_G (g_j(G) - sum_{i in G} pi_i).

The inner minimum (pricing, :func:`price`) is exact by enumeration: for thresholds ``(tau_c, tau_w)`` on the group's largest
``c`` and ``web``, each unit takes its cheapest path under both, and with the group's counts of each type fixed,
``raw_j``, the gain factor and so coverage and the remaining-firepower term are fixed too (``Z_i`` depends on
the type only), so the best group takes the units of least ``w - pi`` of each type. Where the thresholds are
too many, ``c`` and ``web`` are rounded down to a grid first: that lowers ``g_j`` (a larger gain, a shorter time,
looser coverage), so the minimum stays a valid under-estimate and the bound stays sound, only weaker. Columns
found are costed exactly (:func:`group_cost`) before they enter the master.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from wta_jax.model import FEASIBLE_TOL
from wta_jax.params import BZ, HQ, ZH, ZJ, Params
from wta_jax.solvers.exact import _pareto

TYPES = (ZH, HQ, ZJ, BZ)
_INF = np.inf
# Coverage is tested with the scorer's tolerance (a plan counts as feasible while V <= FEASIBLE_TOL, so each
# target may fall short of z_min Zs_j, or exceed z_max Zs_j, by that share of Zs_j): the bound then holds for every
# plan the scorer calls feasible (its lam V >= 0 only raises J).
COVER_TOL = FEASIBLE_TOL


@dataclasses.dataclass
class TargetData:
    """What pricing needs of one target ``j``: its options and the threshold grid."""

    j: int
    zs: float
    opt_unit: np.ndarray  # [O] unit of each (Pareto-kept, allowed) option
    opt_path: np.ndarray  # [O]
    c: np.ndarray  # [O] exact
    web: np.ndarray  # [O]
    w: np.ndarray  # [O] b2 m / M0 + b4 de / De0
    tc: np.ndarray  # [A] threshold grid on c (each option's c rounded down onto it)
    tw: np.ndarray  # [B] threshold grid on web
    la: np.ndarray  # [O] grid index of each option's c (rounded down)
    lb: np.ndarray  # [O] grid index of each option's web


def _grid(values: np.ndarray, most: int) -> tuple[np.ndarray, np.ndarray]:
    """Thresholds and each value's index on them: the distinct values where they are at most ``most``, else
    ``most`` quantiles, each value rounded down onto the largest threshold not above it."""
    u = np.unique(values)
    if len(u) > most:
        u = np.unique(np.quantile(u, np.linspace(0.0, 1.0, most), method="inverted_cdf"))
        u[0] = min(u[0], values.min())
    idx = np.searchsorted(u, values, side="right") - 1
    return u, idx


@dataclasses.dataclass
class Problem:
    n: int  # all units (padding included)
    units: np.ndarray  # real units
    unit_type: np.ndarray  # [n]
    Z: np.ndarray  # [n]
    atk: np.ndarray  # [4] firepower by type
    counts: np.ndarray  # [4] real units of each type
    targets: list  # TargetData per real target
    p: Params
    T0: float
    S0: float


def problem(d: dict, p: Params, grid_c: int = 64, grid_w: int = 16) -> Problem | None:
    """One scenario's pricing data (``d`` as :func:`wta_jax.solvers.exact.solve_exact` takes it), or ``None``
    where a real target has no allowed path."""
    umask = np.asarray(d["unit_mask"], bool)
    units = np.flatnonzero(umask)
    b1, b2, b3, b4 = (float(b) for b in p.beta)
    M0, De0 = float(d["M0"]), float(d["De0"])
    ut = np.asarray(d["unit_type"])
    c = np.asarray(d["c"], np.float64)
    web = np.asarray(d["web"], np.float64)
    w = b2 * np.asarray(d["m"], np.float64) / M0 + b4 * np.asarray(d["de"], np.float64) / De0
    allowed = np.asarray(d["allowed"], bool)
    out = []
    for j in np.flatnonzero(np.asarray(d["target_mask"], bool)):
        ou, oq = [], []
        for i in units:
            q = np.flatnonzero(allowed[i, j])
            if q.size:
                q = q[_pareto(c[i, j, q], web[i, j, q], w[i, j, q])]
            ou += [i] * len(q)
            oq += list(q)
        if not ou:
            return None
        ou, oq = np.asarray(ou), np.asarray(oq)
        cc, ww, wf = c[ou, j, oq], web[ou, j, oq], w[ou, j, oq]
        tc, la = _grid(cc, grid_c)
        tw, lb = _grid(ww, grid_w)
        out.append(TargetData(int(j), float(np.asarray(d["target_fp"])[j]), ou, oq, cc, ww, wf, tc, tw, la, lb))
    atk = np.asarray(p.atk, np.float64)
    counts = np.array([int((ut[units] == t).sum()) for t in range(4)])
    return Problem(len(umask), units, ut, np.asarray(d["Z"], np.float64), atk, counts, out, p,
                   float(d["T0"]), float(d["S0"]))


def _target_value(pr: Problem, td: TargetData, maxc: float, maxweb: float, n_by_type: np.ndarray,
                  sum_w: float) -> float:
    """``g_j`` of a group with these maxima, counts and path-cost sum (``inf`` where coverage fails)."""
    p = pr.p
    b1, _, b3, _ = (float(b) for b in p.beta)
    raw = float(n_by_type @ pr.atk)
    f = raw * (1.0 + p.hq_gain * n_by_type[HQ] + p.zh_gain * (1.0 - maxweb) * n_by_type[ZH])
    if f < (p.z_min - COVER_TOL) * td.zs or raw > (p.z_max + COVER_TOL) * td.zs:
        return _INF
    return (b1 * maxc / (pr.T0 * (1.0 + p.bz_gain * n_by_type[BZ])) + sum_w
            + b3 * (raw - p.eta * max(0.0, f - td.zs)) / pr.S0)


def group_cost(pr: Problem, td: TargetData, group: np.ndarray) -> tuple[float, np.ndarray]:
    """The exact ``g_j(G)`` of the units ``group`` sent to ``td``'s target with their best paths, and those
    paths (``inf`` where no choice of paths covers the target). Thresholds on the group's own options."""
    sel = np.isin(td.opt_unit, group)
    cs, ws = np.unique(td.c[sel]), np.unique(td.web[sel])
    n_by_type = np.bincount(pr.unit_type[group], minlength=4).astype(np.float64)
    best, best_paths = _INF, None
    for tc in cs:
        for tw in ws:
            paths, total, ok = [], 0.0, True
            for i in group:
                o = np.flatnonzero((td.opt_unit == i) & (td.c <= tc) & (td.web <= tw))
                if not o.size:
                    ok = False
                    break
                o = o[np.argmin(td.w[o])]
                paths.append(o)
                total += td.w[o]
            if not ok:
                continue
            o = np.asarray(paths)
            v = _target_value(pr, td, float(td.c[o].max()), float(td.web[o].max()), n_by_type, total)
            if v < best:
                best, best_paths = v, td.opt_path[o]
    return best, best_paths


def price(pr: Problem, td: TargetData, pi: np.ndarray, top: int = 4) -> tuple[float, list[np.ndarray]]:
    """``min_G ĝ_j(G) - sum_{i in G} pi_i`` over every group (``ĝ``: ``c``, ``web`` rounded down onto the grid,
    ``ĝ <= g_j``), and up to ``top`` of the best groups (their unit arrays), best first."""
    p = pr.p
    b1, _, b3, _ = (float(b) for b in p.beta)
    A, B = len(td.tc), len(td.tw)
    n = pr.n
    # Wt[i, a, b]: least w - pi of unit i over its options with grid indices <= (a, b).
    Wt = np.full((n, A, B), _INF)
    for o in range(len(td.opt_unit)):
        i = td.opt_unit[o]
        v = td.w[o] - pi[i]
        Wt[i, td.la[o]:, td.lb[o]:] = np.minimum(Wt[i, td.la[o]:, td.lb[o]:], v)
    prefix, order = [], []  # per type: [A, B, n_t + 1] sums of the n cheapest, and their unit order
    for t in TYPES:
        ids = pr.units[pr.unit_type[pr.units] == t]
        vals = Wt[ids]  # [n_t, A, B]
        srt = np.argsort(vals, axis=0, kind="stable")
        sv = np.take_along_axis(vals, srt, axis=0)
        cum = np.concatenate([np.zeros((1, A, B)), np.cumsum(sv, axis=0)], axis=0)  # inf once ineligible
        prefix.append(np.moveaxis(cum, 0, -1))
        order.append((ids, srt))
    nz, nh, nj, nb = (np.arange(k + 1, dtype=np.float64) for k in pr.counts)
    raw = (pr.atk[ZH] * nz[:, None, None, None] + pr.atk[HQ] * nh[None, :, None, None]
           + pr.atk[ZJ] * nj[None, None, :, None] + pr.atk[BZ] * nb[None, None, None, :])  # [z, h, j, b]
    best_val, best_keys = _INF, []
    gain = 1.0 - td.tw  # [B]
    for a in range(A):
        time_a = b1 * td.tc[a] / (pr.T0 * (1.0 + p.bz_gain * nb))  # [nb]
        # tot[b, z, h, j, bz]
        mult = (1.0 + p.hq_gain * nh[None, None, :, None, None]
                + p.zh_gain * gain[:, None, None, None, None] * nz[None, :, None, None, None])
        f = raw[None] * mult
        ok = (f >= (p.z_min - COVER_TOL) * td.zs) & (raw[None] <= (p.z_max + COVER_TOL) * td.zs)
        phi = b3 * (raw[None] - p.eta * np.maximum(0.0, f - td.zs)) / pr.S0
        tot = (np.where(ok, phi, _INF) + time_a[None, None, None, None, :]
               + prefix[0][a][:, :, None, None, None] + prefix[1][a][:, None, :, None, None]
               + prefix[2][a][:, None, None, :, None] + prefix[3][a][:, None, None, None, :])
        flat = np.argmin(tot)
        v = tot.flat[flat]
        if np.isfinite(v):
            best_keys.append((v, a, np.unravel_index(flat, tot.shape)))
        best_val = min(best_val, v)
    best_keys.sort(key=lambda x: x[0])
    groups = []
    for v, a, (b, *cnt) in best_keys[:top]:
        members = []
        for t, k in zip(range(4), cnt):
            ids, srt = order[t]
            members += list(ids[srt[:k, a, b]])
        groups.append(np.asarray(sorted(members), np.int64))
    return float(best_val), groups
