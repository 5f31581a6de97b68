"""The exact solver: the least ``J`` over feasible plans, by dynamic programming over subsets of units.

Once the groups are fixed the cost separates over targets (docs/model.md section 4)::

    J = sum_j g_j(G_j),   g_j(G) = b1 t_j / T0 + sum_{i in G} (b2 m_i / M0 + b4 de_i / De0)
                                   + b3 (raw_j - eta max(0, F_j - Zs_j)) / S0

(the reserve term ``b3 (1 - S / S0)`` is rewritten with ``S0 - S = sum_j raw_j - eta sum_j excess_j``; a feasible
plan has ``V = 0``). Inside a group the paths interact only through two max-terms: ``max c`` (group time) and
``max web`` (the command link's gain). Both are handled exactly by enumerating thresholds: for thresholds
``(tau_c, tau_w)`` every unit independently takes its cheapest path with ``c <= tau_c`` and ``web <= tau_w``;
the least over thresholds of ``A_G tau_c + sum_i w_i + phi_G(tau_w)`` is ``g_j(G)`` (the optimum's own maxima are
among the thresholds, and every threshold's value bounds the cost of the paths it picks from above). Paths that
are worse in ``c``, ``web`` and ``w`` at once are dropped first (Pareto pruning).

Then ``f_j(S) = min_{T subset of S} f_{j-1}(S \\ T) + g_j(T)`` over the ``3^N`` pairs; units outside the final
set stay in reserve. Up to ``MAX_UNITS`` units.
"""
from __future__ import annotations

import functools

import numpy as np

from wta_jax.params import BZ, HQ, ZH, Params

MAX_UNITS = 12
_BIG = 1e30


class TooLargeError(ValueError):
    pass


@functools.lru_cache(maxsize=4)
def _subset_pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    """All ``(S, T)`` with ``T`` a non-empty subset of ``S``, as two int arrays (``3^n - 2^n`` pairs)."""
    full = np.arange(1 << n)
    out_s, out_t = [], []
    for t in full[1:]:
        s = full[(full & t) == t]
        out_s.append(s)
        out_t.append(np.full(s.size, t))
    return np.concatenate(out_s), np.concatenate(out_t)


def _pareto(c: np.ndarray, web: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Indices of the options not dominated in (c, web, w) (ties: the first is kept)."""
    n = len(c)
    keep = []
    for a in range(n):
        dom = (c <= c[a]) & (web <= web[a]) & (w <= w[a]) & ((c < c[a]) | (web < web[a]) | (w < w[a]))
        same = (c == c[a]) & (web == web[a]) & (w == w[a])
        if not dom.any() and not same[:a].any():
            keep.append(a)
    return np.asarray(keep, np.int64)


def solve_exact(d: dict, p: Params, prefix: tuple[np.ndarray, np.ndarray] | None = None
                ) -> tuple[np.ndarray, np.ndarray, float] | None:
    """One scenario's optimum. ``d``: numpy arrays of one scenario's :class:`Derived` plus ``unit_type``,
    ``target_fp``, ``unit_mask``, ``target_mask``.

    ``prefix = (target [t], path [t])``: the decisions of the first ``t`` units, fixed (target -1: reserve);
    then the optimum among the plans that begin with them -- the best completion of a partial plan, which is
    what an expert would do from a state a policy reached (:func:`wta_jax.agents.imitation.completion_labels`).
    Each fixed unit keeps only its own (target, path) and must end in its group; a fixed reserve unit joins none.

    Returns ``(target [N], path [N], J*)`` or ``None`` when no plan (with that prefix) is feasible.

    Raises:
        TooLargeError: more than ``MAX_UNITS`` real units.
    """
    umask = np.asarray(d["unit_mask"], bool)
    tmask = np.asarray(d["target_mask"], bool)
    units = np.flatnonzero(umask)
    targets = np.flatnonzero(tmask)
    n, k = len(units), len(targets)
    if n > MAX_UNITS:
        raise TooLargeError(f"exact handles at most {MAX_UNITS} units (3^N subset pairs); this scenario has {n}. "
                            f"Use --method local for larger instances")
    n_all = len(umask)
    allowed_all = np.array(d["allowed"], bool)  # [N, K, L], narrowed below for a fixed prefix
    must = 0  # bit set of the (real) units the prefix assigns: the final set holds them all
    if prefix is not None:
        fixed_t, fixed_q = (np.asarray(x, np.int64) for x in prefix)
        for u, (j, q) in enumerate(zip(fixed_t, fixed_q)):
            if j >= 0 and not (j < len(tmask) and 0 <= q < allowed_all.shape[-1] and umask[u] and tmask[j]
                               and allowed_all[u, j, q]):
                raise ValueError(f"prefix unit {u} takes target {j} path {q}, which is not allowed")
            keep = np.zeros_like(allowed_all[u])
            if j >= 0:
                keep[j, q] = True
                must |= 1 << int(np.searchsorted(units, u))
            allowed_all[u] = keep
    if k == 0:
        return np.full(n_all, -1, np.int32), np.zeros(n_all, np.int32), 0.0
    b1, b2, b3, b4 = p.beta
    T0, M0, De0, S0 = (float(d[x]) for x in ("T0", "M0", "De0", "S0"))
    ut = np.asarray(d["unit_type"])[units]
    Z = np.asarray(d["Z"], np.float64)[units]
    zs_all = np.asarray(d["target_fp"], np.float64)
    full = np.arange(1 << n)
    member = ((full[:, None] >> np.arange(n)[None, :]) & 1).astype(np.float64)  # [2^n, n]
    raw = member @ Z
    hq, zh, bz = (member @ (ut == t).astype(np.float64) for t in (HQ, ZH, BZ))
    g = np.full((k, 1 << n), np.inf)
    choice: list[dict] = []
    for jj, j in enumerate(targets):
        zs = zs_all[j]
        c = np.asarray(d["c"], np.float64)[units, j]  # [n, L]
        web = np.asarray(d["web"], np.float64)[units, j]
        w = b2 * np.asarray(d["m"], np.float64)[units, j] / M0 + b4 * np.asarray(d["de"], np.float64)[units, j] / De0
        allowed = allowed_all[units, j]
        opts = []
        for i in range(n):
            q = np.flatnonzero(allowed[i])
            opts.append(q[_pareto(c[i, q], web[i, q], w[i, q])] if q.size else q)
        all_q = [(i, q) for i in range(n) for q in opts[i]]
        if not all_q:
            choice.append({})
            continue
        tc = np.unique([c[i, q] for i, q in all_q])
        tw = np.unique([web[i, q] for i, q in all_q])
        # Wt[i, a, b]: cheapest w of unit i with c <= tc[a] and web <= tw[b].
        Wt = np.full((n, len(tc), len(tw)), _BIG)
        for i in range(n):
            for q in opts[i]:
                sel = (tc[:, None] >= c[i, q]) & (tw[None, :] >= web[i, q])
                Wt[i] = np.where(sel, np.minimum(Wt[i], w[i, q]), Wt[i])
        A = b1 / (T0 * (1.0 + p.bz_gain * bz))  # [2^n]
        gain = 1.0 - tw  # [B]
        F = raw[:, None] * (1.0 + p.hq_gain * hq[:, None] + p.zh_gain * gain[None, :] * zh[:, None])  # [2^n, B]
        ok = (F >= p.z_min * zs - 1e-9) & (raw[:, None] <= p.z_max * zs + 1e-9)
        phi = np.where(ok, b3 * (raw[:, None] - p.eta * np.maximum(0.0, F - zs)) / S0, np.inf)
        best = np.full(1 << n, np.inf)
        arg_a = np.zeros(1 << n, np.int64)
        arg_b = np.zeros(1 << n, np.int64)
        flatW = Wt.reshape(n, -1)
        chunk = max(1, 2_000_000 // flatW.shape[1])
        for s0 in range(1, 1 << n, chunk):
            sl = slice(s0, min(s0 + chunk, 1 << n))
            sw = (member[sl] @ flatW).reshape(-1, len(tc), len(tw))
            sw = np.where(sw >= _BIG / 2, np.inf, sw)
            tot = A[sl, None, None] * tc[None, :, None] + sw + phi[sl, None, :]
            # Without a command unit the gain does not matter: only the loosest web threshold is needed,
            # which the full enumeration covers anyway (phi is constant in b then).
            flat = tot.reshape(tot.shape[0], -1)
            idx = np.argmin(flat, axis=1)
            best[sl] = flat[np.arange(flat.shape[0]), idx]
            arg_a[sl], arg_b[sl] = np.divmod(idx, len(tw))
        g[jj] = best
        choice.append({"tc": tc, "tw": tw, "a": arg_a, "b": arg_b, "opts": opts, "c": c, "web": web, "w": w})
    # DP over targets.
    s_idx, t_idx = _subset_pairs(n)
    f = np.full(1 << n, np.inf)
    f[0] = 0.0
    back = []
    for jj in range(k):
        vals = f[s_idx ^ t_idx] + g[jj, t_idx]
        order = np.lexsort((vals, s_idx))
        s_sorted = s_idx[order]
        first = np.concatenate([[True], s_sorted[1:] != s_sorted[:-1]])
        nf = np.full(1 << n, np.inf)
        bt = np.zeros(1 << n, np.int64)
        nf[s_sorted[first]] = vals[order][first]
        bt[s_sorted[first]] = t_idx[order][first]
        back.append(bt)
        f = nf
    s_best = int(np.argmin(np.where((full & must) == must, f, np.inf)))
    if not np.isfinite(f[s_best]):
        return None
    target = np.full(n_all, -1, np.int32)
    path = np.zeros(n_all, np.int32)
    s = s_best
    for jj in range(k - 1, -1, -1):
        t = int(back[jj][s])
        ch = choice[jj]
        tau_c, tau_w = ch["tc"][ch["a"][t]], ch["tw"][ch["b"][t]]
        for i in range(n):
            if t >> i & 1:
                q = ch["opts"][i]
                fits = q[(ch["c"][i, q] <= tau_c) & (ch["web"][i, q] <= tau_w)]
                qi = fits[np.argmin(ch["w"][i, fits])]
                target[units[i]], path[units[i]] = targets[jj], qi
        s ^= t
    return target, path, float(f[s_best])
