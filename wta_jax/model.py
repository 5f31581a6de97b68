"""docs/model.md sections 3 and 4 in pure JAX: derived per-path quantities, and the cost ``J`` of a plan.

The one definition of every quantity: the environment, the solvers, the evaluator and the benchmarks all call
these functions. Shapes: ``N`` units, ``K`` targets, ``L`` paths per pair; a leading ``S`` where a set of
scenarios is batched (use ``jax.vmap``). Scenarios of different sizes are padded and masked
(``unit_mask``, ``target_mask``): a padded unit is always in reserve with no firepower, a padded target
needs nothing and is never assigned.

Example:
    >>> scen = scenarios_from_set(load_set("s1.npz"))             # doctest: +SKIP
    >>> der = jax.vmap(derive, (0, None))(scen, params)           # doctest: +SKIP
    >>> fig = jax.vmap(cost, (0, 0, None, 0, 0))(scen, der, params, target, path)  # doctest: +SKIP
    >>> fig.J.shape                                                # doctest: +SKIP
    (S,)
"""
from __future__ import annotations

from typing import Mapping, NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from wta_jax.params import BZ, HQ, ZH, Params

FEASIBLE_TOL = 1e-5  # V below this counts as 0 (float32 rounding of an exactly covered target)


@struct.dataclass
class Scenario:
    """The tensors of one scenario (docs/model.md section 7), as JAX arrays."""

    unit_type: chex.Array  # [N] int32, 0 zh, 1 hq, 2 zj, 3 bz
    unit_mask: chex.Array  # [N] bool, False for padding
    target_fp: chex.Array  # [K] float32, Zs (1.0 for padding)
    target_mask: chex.Array  # [K] bool
    day: chex.Array  # [] int32
    path_valid: chex.Array  # [N, K, L] bool
    dis: chex.Array  # [N, K, L] m
    cong: chex.Array  # [N, K, L] in [0, 1]
    exposed: chex.Array  # [N, K, L] m
    danger: chex.Array  # [N, K, L]


@struct.dataclass
class Derived:
    """Section 3: per-unit constants and per-path quantities, plus the scenario's normalisers."""

    Z: chex.Array  # [N] offensive firepower Z_i (0 for padding)
    Df: chex.Array  # [N] defensive capability
    Im: chex.Array  # [N] priority (day/night for command units)
    c: chex.Array  # [N, K, L] travel time, minutes
    allowed: chex.Array  # [N, K, L] bool: valid and within the supply radius
    m: chex.Array  # [N, K, L] threat of the unit on this path
    web: chex.Array  # [N, K, L] communication loss
    Pdes: chex.Array  # [N, K, L] route destruction
    Ele: chex.Array  # [N, K, L] electromagnetic interference
    de: chex.Array  # [N, K, L] dynamic-environment impact
    T0: chex.Array  # [] normalisers
    M0: chex.Array
    De0: chex.Array
    S0: chex.Array
    Lref: chex.Array  # [] largest shortest-path length over reachable pairs
    Lmax: chex.Array  # [] largest valid path length


@struct.dataclass
class Figures:
    """Every figure of a plan (docs/model.md section 4). All scalars."""

    J: chex.Array
    T: chex.Array
    M: chex.Array
    S: chex.Array
    De: chex.Array
    V: chex.Array
    feasible: chex.Array
    path_length: chex.Array
    makespan: chex.Array


FIGURE_NAMES = ("J", "T", "M", "S", "De", "V", "feasible", "path_length", "makespan")


def scenarios_from_set(data: Mapping[str, np.ndarray]) -> Scenario:
    """A whole set as one batched :class:`Scenario` (leading axis ``S``), float32 on the default device."""
    s, n, k, l = np.asarray(data["path_valid"]).shape
    unit_mask = data.get("unit_mask", np.ones((s, n), bool))
    target_mask = data.get("target_mask", np.ones((s, k), bool))
    return Scenario(
        unit_type=jnp.asarray(data["unit_type"], jnp.int32),
        unit_mask=jnp.asarray(unit_mask, bool),
        target_fp=jnp.asarray(np.where(target_mask, data["target_fp"], 1.0), jnp.float32),
        target_mask=jnp.asarray(target_mask, bool),
        day=jnp.asarray(data["day"], jnp.int32),
        path_valid=jnp.asarray(data["path_valid"], bool),
        dis=jnp.asarray(data["dis"], jnp.float32),
        cong=jnp.asarray(data["cong"], jnp.float32),
        exposed=jnp.asarray(data["exposed"], jnp.float32),
        danger=jnp.asarray(data["danger"], jnp.float32),
    )


def pad_scenarios(sets: list[Mapping[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Concatenate sets of different sizes into one, padding ``N``, ``K``, ``L`` and masking the padding."""
    n = max(np.asarray(d["path_valid"]).shape[1] for d in sets)
    k = max(np.asarray(d["path_valid"]).shape[2] for d in sets)
    l = max(np.asarray(d["path_valid"]).shape[3] for d in sets)
    out: dict[str, list] = {key: [] for key in ("unit_type", "unit_mask", "target_fp", "target_mask", "day",
                                                  "path_valid", "dis", "cong", "exposed", "danger")}
    for d in sets:
        s, dn, dk, dl = np.asarray(d["path_valid"]).shape
        pad3 = ((0, 0), (0, n - dn), (0, k - dk), (0, l - dl))
        out["unit_type"].append(np.pad(d["unit_type"], ((0, 0), (0, n - dn)), constant_values=2))
        out["unit_mask"].append(np.pad(np.ones((s, dn), bool), ((0, 0), (0, n - dn))))
        out["target_fp"].append(np.pad(d["target_fp"], ((0, 0), (0, k - dk)), constant_values=1.0))
        out["target_mask"].append(np.pad(np.ones((s, dk), bool), ((0, 0), (0, k - dk))))
        out["day"].append(np.asarray(d["day"]))
        for key in ("path_valid", "dis", "cong", "exposed", "danger"):
            out[key].append(np.pad(d[key], pad3))
    return {key: np.concatenate(v) for key, v in out.items()}


def _per_type(values, unit_type: chex.Array) -> chex.Array:
    return jnp.asarray(values, jnp.float32)[unit_type]


def derive(scen: Scenario, p: Params) -> Derived:
    """Section 3 for one scenario. ``p`` is static (a hashable frozen dataclass)."""
    ut = scen.unit_type
    umask = scen.unit_mask.astype(jnp.float32)
    valid = scen.path_valid & scen.unit_mask[:, None, None] & scen.target_mask[None, :, None]
    v = _per_type(p.speed, ut)[:, None, None]
    Z = _per_type(p.atk, ut) * umask
    Df = _per_type(p.dfn, ut)
    imp_zh = jnp.where(scen.day == 1, p.imp_zh_day, p.imp_zh_night)
    Im = jnp.where(ut == ZH, imp_zh, _per_type(p.imp, ut))
    dis = jnp.where(valid, scen.dis, 0.0)
    Lmax = jnp.max(dis)
    Lref = jnp.max(jnp.where(valid[..., 0], dis[..., 0], 0.0))
    c = dis / (60.0 * v) * (1.0 + scen.cong)
    allowed = valid & (dis <= _per_type(p.supply, ut)[:, None, None] * Lref)
    D = scen.exposed / p.l0_m
    W = scen.danger
    m = Im[:, None, None] * D * W / Df[:, None, None]
    web = dis / (p.d0_m + Lmax)
    Pdes = 1.0 - jnp.exp(-D * W)
    Ele = jnp.where(c <= p.t_th_min, p.k1 * c,
                    p.k1 * p.t_th_min + p.k2 * (jnp.exp(jnp.minimum((c - p.t_th_min) / p.t_th_min, 20.0)) - 1.0))
    dni = jnp.where(scen.day == 1, 1.0, p.dni_night)
    de = (web / (1.0 + web) + Pdes + Ele) / dni
    zero = jnp.zeros_like(c)
    c, m, web, Pdes, Ele, de = (jnp.where(valid, x, zero) for x in (c, m, web, Pdes, Ele, de))
    nvalid = jnp.maximum(valid.sum(), 1)
    K = scen.target_mask.sum()
    mean = lambda x: jnp.sum(jnp.where(valid, x, 0.0)) / nvalid  # noqa: E731
    return Derived(Z=Z, Df=Df, Im=Im, c=c, allowed=allowed, m=m, web=web, Pdes=Pdes, Ele=Ele, de=de,
                   T0=K * mean(c), M0=K * mean(m) + 1e-9, De0=K * mean(de), S0=jnp.sum(Z), Lref=Lref, Lmax=Lmax)


@struct.dataclass
class Groups:
    """Per-target aggregates of a (partial) plan: what the cost and the environment's observation read."""

    raw: chex.Array  # [K] raw firepower sum Z_i
    n_units: chex.Array  # [K]
    hqnum: chex.Array  # [K]
    zhnum: chex.Array  # [K]
    bznum: chex.Array  # [K]
    cmax: chex.Array  # [K] max c over the group (0 if empty)
    webmax: chex.Array  # [K] max web over the group (0 if empty)
    Msum: chex.Array  # [K]
    Desum: chex.Array  # [K]
    dis_sum: chex.Array  # [K]
    bad: chex.Array  # [] units on a path that is not allowed


def group_stats(scen: Scenario, der: Derived, target: chex.Array, path: chex.Array) -> Groups:
    """Aggregate a plan (``target [N]``, -1 reserve; ``path [N]``) into its groups."""
    k = scen.target_fp.shape[0]
    assigned = (target >= 0) & scen.unit_mask
    t = jnp.clip(target, 0, k - 1)
    q = jnp.clip(path, 0, der.c.shape[2] - 1)
    idx = jnp.arange(target.shape[0])
    pick = lambda x: x[idx, t, q]  # noqa: E731
    onehot = (assigned[:, None] & (t[:, None] == jnp.arange(k)[None, :])).astype(jnp.float32)  # [N, K]
    ut = scen.unit_type
    gsum = lambda x: onehot.T @ x  # noqa: E731  [N] -> [K]
    gmax = lambda x: jnp.max(jnp.where(onehot > 0, x[:, None], 0.0), axis=0)  # noqa: E731  values >= 0
    return Groups(
        raw=gsum(der.Z), n_units=gsum(jnp.ones_like(der.Z)),
        hqnum=gsum((ut == HQ).astype(jnp.float32)), zhnum=gsum((ut == ZH).astype(jnp.float32)),
        bznum=gsum((ut == BZ).astype(jnp.float32)),
        cmax=gmax(pick(der.c)), webmax=gmax(pick(der.web)),
        Msum=gsum(pick(der.m)), Desum=gsum(pick(der.de)), dis_sum=gsum(pick(scen.dis) * assigned),
        bad=jnp.sum(assigned & ~pick(der.allowed)).astype(jnp.float32),
    )


class TargetTerms(NamedTuple):
    """The per-target terms of section 4 (elementwise over any shape of groups): ``J`` is their weighted sum."""

    t: chex.Array  # group time t_j
    F: chex.Array  # effective firepower F_j
    over: chex.Array  # max(0, F_j - Zs_j), the engaged part of s_force
    V: chex.Array  # the target's violation (without not-allowed paths)


def target_terms(g: Groups, zs: chex.Array, p: Params) -> TargetTerms:
    """Section 4 per target, from group aggregates ``g`` and target firepower ``zs`` (broadcastable)."""
    F = g.raw * (1.0 + p.hq_gain * g.hqnum + p.zh_gain * (1.0 - g.webmax) * g.zhnum)
    V = (jnp.maximum(0.0, p.z_min * zs - F) + jnp.maximum(0.0, g.raw - p.z_max * zs)) / zs
    return TargetTerms(t=g.cmax / (1.0 + p.bz_gain * g.bznum), F=F, over=jnp.maximum(0.0, F - zs), V=V)


def figures_from_groups(scen: Scenario, der: Derived, g: Groups, p: Params) -> Figures:
    """Section 4 from the group aggregates. Padded targets contribute nothing."""
    tm = scen.target_mask.astype(jnp.float32)
    tt = target_terms(g, scen.target_fp, p)
    S = (der.S0 - jnp.sum(g.raw * tm)) + p.eta * jnp.sum(tm * tt.over)
    V = jnp.sum(tm * tt.V) + g.bad
    T, M, De = jnp.sum(tm * tt.t), jnp.sum(tm * g.Msum), jnp.sum(tm * g.Desum)
    b = p.beta
    J = b[0] * T / der.T0 + b[1] * M / der.M0 + b[2] * (1.0 - S / der.S0) + b[3] * De / der.De0 + p.lam * V
    return Figures(J=J, T=T, M=M, S=S, De=De, V=V, feasible=V <= FEASIBLE_TOL, path_length=jnp.sum(g.dis_sum),
                   makespan=jnp.max(tm * tt.t))


def cost(scen: Scenario, der: Derived, p: Params, target: chex.Array, path: chex.Array) -> Figures:
    """Every figure of the plan ``target [N]`` (-1 = reserve), ``path [N]`` for one scenario.

    Jittable and vmappable over plans and scenarios; ``p`` must be static (close over it or mark it static).
    """
    return figures_from_groups(scen, der, group_stats(scen, der, target, path), p)


def move_figures(scen: Scenario, der: Derived, p: Params, target: chex.Array, path: chex.Array
                 ) -> tuple[chex.Array, chex.Array]:
    """``J`` and ``V`` of every plan one move away from ``target, path [N]``: unit ``i`` re-assigned to action
    ``a`` (0 reserve, ``1 + k L + l`` target ``k`` by path ``l``), the other units unchanged: ``J, V [N, 1 + K L]``.

    The same figures as :func:`cost` of each neighbour (equal up to float rounding; tested), in ``O(N^2 K + N K L)``
    instead of a full evaluation per neighbour: ``J`` is a constant plus a sum of per-target terms, so the plan
    with unit ``i`` moved is the plan with ``i`` in reserve (``N`` evaluations) with target ``k``'s term
    replaced by that of its group plus ``i`` on path ``l``. Moves onto paths that are not allowed count their unit
    as a violation, as :func:`cost` does.
    """
    n, k, l = der.c.shape
    tm = scen.target_mask.astype(jnp.float32)
    b = p.beta
    without = jnp.where(jnp.eye(n, dtype=bool), -1, target[None, :])  # [N, N]: plan i has unit i in reserve
    g = jax.vmap(lambda t: group_stats(scen, der, t, path))(without)  # fields [N, K] (bad [N])
    f = jax.vmap(lambda gg: figures_from_groups(scen, der, gg, p))(g)  # [N]

    def term(gr, tt):
        """Target ``j``'s share of ``J`` and of ``V``: section 4's sums, split per target."""
        share = (b[0] * tt.t / der.T0 + b[1] * gr.Msum / der.M0 + b[2] * (gr.raw - p.eta * tt.over) / der.S0
                 + b[3] * gr.Desum / der.De0)
        return share, tt.V

    zs = scen.target_fp
    j0, v0 = term(g, target_terms(g, zs[None, :], p))  # [N, K]
    ut = scen.unit_type
    one = lambda x: x[:, None, None]  # noqa: E731  [N] -> [N, 1, 1]
    lift = lambda x: x[:, :, None]  # noqa: E731  [N, K] -> [N, K, 1]
    added = g.replace(raw=lift(g.raw) + one(der.Z), n_units=lift(g.n_units) + 1.0,
                      hqnum=lift(g.hqnum) + one((ut == HQ).astype(jnp.float32)),
                      zhnum=lift(g.zhnum) + one((ut == ZH).astype(jnp.float32)),
                      bznum=lift(g.bznum) + one((ut == BZ).astype(jnp.float32)),
                      cmax=jnp.maximum(lift(g.cmax), der.c), webmax=jnp.maximum(lift(g.webmax), der.web),
                      Msum=lift(g.Msum) + der.m, Desum=lift(g.Desum) + der.de,
                      dis_sum=lift(g.dis_sum) + scen.dis)
    j1, v1 = term(added, target_terms(added, zs[None, :, None], p))  # [N, K, L]
    w = tm[None, :, None]
    dJ = w * (j1 - lift(j0))
    dV = w * (v1 - lift(v0)) + (~der.allowed).astype(jnp.float32)
    real = scen.unit_mask[:, None, None]  # a padding unit counts nowhere, wherever it is sent
    dJ, dV = jnp.where(real, dJ, 0.0), jnp.where(real, dV, 0.0)
    J = f.J[:, None, None] + dJ + p.lam * dV
    V = f.V[:, None, None] + dV
    return (jnp.concatenate([f.J[:, None], J.reshape(n, -1)], 1),
            jnp.concatenate([f.V[:, None], V.reshape(n, -1)], 1))


def score_plans(scen: Scenario, der: Derived, p: Params, target: chex.Array, path: chex.Array) -> Figures:
    """Many plans of one scenario: ``target, path [P, N]`` -> figures ``[P]``."""
    return jax.vmap(cost, (None, None, None, 0, 0))(scen, der, p, target, path)


def derive_set(scen: Scenario, p: Params) -> Derived:
    """:func:`derive` over a batched set (leading axis ``S``)."""
    return _derive_set(scen, p)


_derive_set = jax.jit(jax.vmap(derive, (0, None)), static_argnums=1)


def cost_set(scen: Scenario, der: Derived, p: Params, target: chex.Array, path: chex.Array) -> Figures:
    """:func:`cost` over a set: one plan per scenario, ``target, path [S, N]`` -> figures ``[S]``."""
    return _cost_set(scen, der, p, target, path)


_cost_set = jax.jit(jax.vmap(cost, (0, 0, None, 0, 0)), static_argnums=2)


def figures_to_dicts(fig: Figures) -> list[dict[str, float]]:
    """Batched figures ``[S]`` -> one plain dict per scenario (JSON-ready)."""
    arrs = {name: np.asarray(getattr(fig, name)) for name in FIGURE_NAMES}
    s = arrs["J"].shape[0]
    return [{name: (bool(arrs[name][i]) if name == "feasible" else float(arrs[name][i])) for name in FIGURE_NAMES}
            for i in range(s)]


def slice_tree(tree, i):
    """Scenario ``i`` of a batched pytree."""
    return jax.tree_util.tree_map(lambda x: x[i], tree)
