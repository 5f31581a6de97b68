"""The cover guard: which actions still leave a plan in which every target can be covered.

A plan is feasible only when every target ``j`` ends with ``F_j >= z_min Zs[j]`` and ``raw_j <= z_max Zs[j]``
(MODEL.md section 4). Whether the units still to come *can* achieve that is bin covering (NP-hard), so the
guard combines two tests, each of them *sound*: an action it masks can never end in a feasible plan. When a
feasible completion exists some action passes (the environment falls back to its ordinary mask otherwise).

Unit ``u`` *can join* target ``t`` when it is assigned after the current unit, has an allowed path to ``t``
and ``raw_t + Z_u <= z_max Zs[t]``. ``g_t`` bounds the gain factor ``F / raw`` that ``t``'s group can still
reach: the hq and zh it has, plus every one that can join it, the zh's links no worse than the group's
longest so far.

**Endgame: exact.** When every unit still to come lies among the episode's last ``R`` units, the guard
decides exactly whether they can cover every target: a covering completion gives each target ``t`` its own
subset ``S_t`` of those units that covers it, so a dynamic programme over the targets, its state the set of
units used so far (``2^R`` states, each step a subset convolution), finds one when one exists. ``R`` is the
largest with ``K (K + 1) 4^R <= DP_BUDGET`` (the work per step grows about so), at most ``N - 1``: 6 units
for s1 (every step of an episode is exact), 7 for s2 (steps 2-9 of 10), 6 for s4, 5 for s5.
The later units' links enter each group's zh gain by their best allowed path; the current unit's own link
by the path of the action: for each target the programme finds the longest link it can bring and still end
covered (:func:`completion_exists`), so the endgame is exact per action. (An earlier version left the own
link out, and one s3 greedy plan of 256 ended 1.4 % short of covering a target through it.)

**Before: conditions that every covering completion meets**, for the targets ``S`` still short after the
action and every subset ``A`` of them:

* **count** (Hall's condition with demands): a short target ``t`` needs ``n_t >= 1`` more units of its own,
  ``n_t`` the fewest of the units that can join it whose raw firepower makes up its lack (below), so at least
  ``sum_{t in A} n_t`` units can join one of ``A``'s targets. Units come whole: a target of ``Zs = 5.1`` with
  no gain in reach needs two units even when a zj of ``Z = 5`` is left;
* **force**: those units' raw firepower is at least the raw firepower ``A``'s targets lack,
  ``sum_{t in A} max(0, z_min Zs[t] / g_t - raw_t)``;
* **room**: each target's lack fits under ``z_max Zs[t] - raw_t``.

Subsets: all of them for ``K <= ALL_SUBSETS_UP_TO`` targets, else the single targets and the whole set.

Both tests run for each outcome a step can have -- reserve, and for each target "the unit joins it and it is
then covered" or "... still short" (the path's ``web`` decides with a zh) -- and :func:`guard_mask` maps them
onto the actions.

**Before: a preference, not a test.** The conditions are necessary, not sufficient: on s5 a third of the
guarded greedy plans still ended infeasible. :func:`certified_mask` marks the actions after which the
*largest-first rule* (MODEL.md section 6's check) still completes a covering -- a sufficient condition -- and
the environment keeps only those where there are any (it can drop an action that could still end feasible,
so it never empties the mask; s5's guarded greedy plans then ended 64 of 64 feasible).
"""
from __future__ import annotations

import functools
import itertools

import chex
import jax
import jax.numpy as jnp
import numpy as np

from wta_jax.model import Derived, Groups, Scenario
from wta_jax.params import HQ, ZH, Params

LATER_WEB = 9  # the least-web feature of wta_jax.env.later_table
ALL_SUBSETS_UP_TO = 8  # targets; 255 subsets
DP_BUDGET = 42 * 4 ** 7  # work of the endgame's dynamic programme per step (s2: 7 units)


@functools.lru_cache(maxsize=None)
def subsets(k: int) -> np.ndarray:
    """``[P, k]`` 0/1 rows: the subsets of targets the count and force conditions check."""
    if k <= ALL_SUBSETS_UP_TO:
        rows = [r for r in itertools.product((0.0, 1.0), repeat=k) if any(r)]
    else:
        rows = [tuple(float(t == j) for t in range(k)) for j in range(k)] + [(1.0,) * k]
    return np.asarray(rows, np.float32).reshape(-1, k)


def endgame_units(n: int, k: int) -> int:
    """``R``: how many last units of an episode the endgame decides exactly (``k (k + 1) 4^R <= DP_BUDGET``)."""
    r = 0
    while r < n - 1 and k * (k + 1) * 4 ** (r + 1) <= DP_BUDGET:  # the current unit is never in it
        r += 1
    return r


@functools.lru_cache(maxsize=None)
def unit_sets(r: int) -> np.ndarray:
    """``[2^r, r]`` 0/1: which of ``r`` units belong to each set (set ``s`` holds unit ``u`` when bit ``u`` of ``s``
    is set)."""
    return ((np.arange(2 ** r)[:, None] >> np.arange(r)) & 1).astype(np.float32)


@functools.lru_cache(maxsize=None)
def _transforms(r: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Static tables over the ``2^r`` sets: ``zeta [2^r, 2^r]`` (``x @ zeta`` sums ``x`` over the parts of each
    set), its inverse ``moebius``, and ``rank [r + 1, 2^r]`` (one-hot set size)."""
    members = unit_sets(r)
    ids = np.arange(2 ** r)
    zeta = ((ids[:, None] & ids[None, :]) == ids[:, None]).astype(np.float32)  # [T, S]: T part of S
    size = members.sum(-1).astype(np.int64)
    moebius = zeta * (-1.0) ** (size[None, :] - size[:, None])
    rank = (size == np.arange(r + 1)[:, None]).astype(np.float32)
    return zeta, moebius.astype(np.float32), rank


def disjoint_unions(f: chex.Array, g: chex.Array) -> chex.Array:
    """``h[S] = sum over splits of S into disjoint T and S - T of f[T] g[S - T]`` (subset convolution), over the
    last axis ``[..., 2^R]``; ``f`` and ``g`` broadcast. By ranked subset sums: a few small matrix products
    (XLA's CPU gathers, and many small operations, were most of the guard's time).

    Example:
        >>> # sets of two units {}, {0}, {1}, {0, 1}: f = "used so far", g = "the next target is covered by"
        >>> disjoint_unions(jnp.array([1.0, 1.0, 0.0, 0.0]), jnp.array([0.0, 0.0, 1.0, 1.0])).tolist()
        [0.0, 0.0, 1.0, 2.0]
    """
    r = int(np.log2(f.shape[-1]))
    zeta, moebius, rank = (jnp.asarray(x) for x in _transforms(r))
    fz = (f[..., None, :] * rank) @ zeta  # [..., R + 1, 2^R] ranked subset sums
    gz = (g[..., None, :] * rank) @ zeta
    hz = jnp.stack([sum(fz[..., i, :] * gz[..., k - i, :] for i in range(k + 1)) for k in range(r + 1)], -2)
    return jnp.sum((hz @ moebius) * rank, -2)


def _gain_bound(p: Params, hq, zh, webmax, join, unit_type):
    """``g_t`` of every outcome, ``[O, K]``, from the groups ``hq, zh, webmax [O, K]`` and ``join [O, N, K]``."""
    joinf = join.astype(jnp.float32)
    hq_more = jnp.einsum("onk,n->ok", joinf, (unit_type == HQ).astype(jnp.float32))
    zh_more = jnp.einsum("onk,n->ok", joinf, (unit_type == ZH).astype(jnp.float32))
    return 1.0 + p.hq_gain * (hq + hq_more) + p.zh_gain * (1.0 - webmax) * (zh + zh_more)


def conditions_hold(p: Params, zs, raw, hq, zh, webmax, short, join, Z, unit_type) -> chex.Array:
    """The count, force and room conditions per outcome: ``[O]`` bool.

    Args (``O`` outcomes, ``K`` targets, ``N`` units):
        zs: ``[K]`` target firepower.
        raw, hq, zh, webmax: ``[O, K]`` each target's group after the outcome (raw firepower, hq and zh counts,
            the largest ``web`` so far).
        short: ``[O, K]`` bool, real targets short of coverage after the outcome.
        join: ``[N, K]`` bool, units still to come with an allowed path to the target (room is checked here).
        Z, unit_type: ``[N]`` the units' firepower and type.
    """
    join = join[None] & (raw[:, None, :] + Z[None, :, None] <= p.z_max * zs + 1e-6)  # [O, N, K]
    gain = _gain_bound(p, hq, zh, webmax, join, unit_type)
    lack = jnp.where(short, jnp.maximum(0.0, p.z_min * zs / gain - raw), 0.0)  # [O, K] raw firepower lacking
    room_ok = jnp.all(lack <= p.z_max * zs - raw + 1e-6 * zs, -1)  # [O]
    # The fewest units that can make up each short target's lack: its largest possible helpers first.
    largest = -jnp.sort(-jnp.where(join, Z[None, :, None], 0.0), axis=1)  # [O, N, K]
    fewest = jnp.sum(jnp.cumsum(largest, 1) < (lack - 1e-6 * zs)[:, None, :], 1) + 1.0
    units = jnp.where(short, jnp.where(lack > 0, fewest, 1.0), 0.0)  # [O, K] more units each target needs

    sub = jnp.asarray(subsets(zs.shape[-1]))  # [P, K]
    active = jnp.einsum("pk,ok->op", sub, 1.0 - short.astype(jnp.float32)) == 0  # [O, P] subsets of S
    helpers = (jnp.einsum("pk,onk->opn", sub, join.astype(jnp.float32)) > 0).astype(jnp.float32)  # [O, P, N]
    count_ok = helpers.sum(-1) >= jnp.einsum("pk,ok->op", sub, units)
    force_ok = jnp.einsum("pk,ok->op", sub, lack) <= jnp.einsum("opn,n->op", helpers, Z) + 1e-6 * jnp.sum(zs)
    return room_ok & jnp.all(~active | (count_ok & force_ok), -1)


def completion_exists(p: Params, zs, tm, raw, hq, zh, webmax, unit, join, web, Z, unit_type
                      ) -> tuple[chex.Array, chex.Array]:
    """Whether the units ``join`` can cover every real target: ``(reserve_ok [], web_limit [K])`` -- the
    current unit in reserve, and, for joining target ``j``, the largest ``web`` of its own path with which a
    covering completion still exists (``-inf``: none; ``+inf``: any path).

    ``raw, hq, zh, webmax [K]``: the groups before the step; ``unit = (Z_i, is_hq, is_zh)`` the current unit;
    ``join [R, K]``: the window's units that can still be sent (allowed path, assigned after the current
    unit), ``web [R, K]`` the least ``web`` of their allowed paths; ``Z, unit_type [R]``; ``tm [K]`` real
    targets.

    The current unit's own link enters only ``j``'s zh gain, ``F = raw (1 + hq_gain hq + zh_gain (1 - W) zh)``
    with ``W`` the group's longest link: for each set ``S`` of later units joining ``j`` with it, coverage holds
    exactly when ``W <= T_S`` (a threshold solved from the coverage condition), so a path of ``web w`` can end
    feasible when ``w <= max T_S`` over the sets ``S`` that leave enough units to cover every other target.
    """
    r, k = join.shape
    members = jnp.asarray(unit_sets(r))
    raw_s, hq_s, zh_s = (members @ jnp.stack([Z, (unit_type == HQ).astype(jnp.float32),
                                              (unit_type == ZH).astype(jnp.float32)], -1)).T  # each [2^R]
    fits = members @ (1.0 - join.astype(jnp.float32)) == 0  # [2^R, K] every unit of the set can join t
    web_set = jnp.maximum(webmax, jnp.max(members[:, :, None] * web, 1, initial=0.0))  # [2^R, K] (R = 0: none)
    empty = jnp.arange(2 ** r)[:, None] == 0

    # Without the current unit: does the set, added to t's group, cover t within z_max?
    rf = raw + raw_s[:, None]
    gain = 1.0 + p.hq_gain * (hq + hq_s[:, None]) + p.zh_gain * (1.0 - web_set) * (zh + zh_s[:, None])
    ok = ((p.z_min * zs - rf * gain) / zs <= 1e-5) & (rf <= p.z_max * zs + 1e-6)
    without = (fits & jnp.where(tm, ok, empty)).astype(jnp.float32)  # [2^R, K]; a padded target takes no units

    # With it: the threshold T_S on the group's longest link (+inf where no zh gain is involved).
    rf = raw + unit[0] + raw_s[:, None]
    h, z = hq + unit[1] + hq_s[:, None], zh + unit[2] + zh_s[:, None]
    need = (p.z_min * zs - 1e-5 * zs) / rf - 1.0 - p.hq_gain * h  # what the zh term must add to the gain
    limit = jnp.where(z > 0, 1.0 - need / (p.zh_gain * jnp.maximum(z, 1.0)), jnp.where(need <= 0, jnp.inf, -jnp.inf))
    usable = fits & tm & (rf <= p.z_max * zs + 1e-6) & (web_set <= limit)
    limit = jnp.where(usable, limit, -jnp.inf)  # [2^R, K]

    # reach[0]: the sets of units that cover every target; reach[1 + j]: every target but j.
    reach = jnp.zeros((1 + k, 2 ** r)).at[:, 0].set(1.0)
    for t in range(k):  # K is static and small
        moved = disjoint_unions(reach, without[:, t])
        reach = (moved.at[1 + t].set(reach[1 + t]) > 0.5).astype(jnp.float32)
    zeta = jnp.asarray(_transforms(r)[0])
    rest = (reach[1:] @ zeta)[:, ::-1] > 0.5  # [K, 2^R]: some subset of the units outside S covers the others
    return jnp.any(reach[0] > 0), jnp.max(jnp.where(rest.T, limit, -jnp.inf), 0)


def constructive_completion(p: Params, zs, raw, hq, short, join, Z, unit_type) -> chex.Array:
    """Whether the *largest-first rule* covers every short target: ``[O]`` bool per outcome. A sufficient
    condition (the rule's assignment is a covering completion), unlike :func:`conditions_hold`'s necessary ones.

    The rule (MODEL.md section 6's check that every scenario has a feasible plan): the units still to come,
    largest raw firepower first, each to the short target it can join (allowed path, ``raw + Z <= z_max Zs``)
    with the largest remaining need; the rest stay in reserve. A target's need is counted in raw firepower
    with the hq it has (``z_min Zs / (1 + hq_gain hq) - raw``): the zh gain is left out (it is never negative),
    so a target the rule calls covered is covered.

    Args (``O`` outcomes, ``K`` targets, ``N`` units): ``zs [K]``; ``raw, hq [O, K]`` and ``short [O, K]`` (real
    targets short of coverage) after the outcome; ``join [N, K]`` the units still to come that have an allowed
    path to the target; ``Z, unit_type [N]``.
    """
    is_hq = (unit_type == HQ).astype(jnp.float32)

    def lacking(raw, hq):  # [O, K]: the raw firepower each target still needs (<= 0: covered)
        return p.z_min * zs / (1.0 + p.hq_gain * hq) - raw

    def covered(raw, hq):
        return (p.z_min * zs - raw * (1.0 + p.hq_gain * hq)) / zs <= 1e-5

    def step(carry, u):
        raw, hq, open_ = carry  # open_ [O, K]: short targets the rule still sends units to
        can = open_ & join[u][None] & (raw + Z[u] <= p.z_max * zs + 1e-6)
        pick = jnp.argmax(jnp.where(can, lacking(raw, hq), -jnp.inf), -1)  # [O]
        sent = (jnp.arange(zs.shape[-1]) == pick[:, None]) & jnp.any(can, -1, keepdims=True)
        raw, hq = raw + sent * Z[u], hq + sent * is_hq[u]
        return (raw, hq, open_ & ~covered(raw, hq)), None

    order = jnp.argsort(-jnp.where(jnp.any(join, -1), Z, -1.0))  # largest first; units that join nothing last
    (raw, hq, open_), _ = jax.lax.scan(step, (raw, hq, short & ~covered(raw, hq)), order)
    return ~jnp.any(open_, -1)


def _outcomes(g: Groups, Zi, ut, short_now, tm):
    """Each target's group after the step's ``1 + 2K`` outcomes -- reserve; joins ``j`` and ``j`` is covered;
    joins ``j`` and ``j`` is still short: ``raw, hq, zh, webmax, short``, each ``[1 + 2K, K]``."""
    K = g.raw.shape[-1]
    eye = jnp.eye(K, dtype=bool)

    def one(x, add):  # [1 + 2K, K]
        return jnp.concatenate([x[None], jnp.where(eye, x + add, x), jnp.where(eye, x + add, x)])

    raw = one(g.raw, Zi)
    hq = one(g.hqnum, (ut == HQ).astype(jnp.float32))
    zh = one(g.zhnum, (ut == ZH).astype(jnp.float32))
    webmax = jnp.broadcast_to(g.webmax, raw.shape)  # the group's max web can only grow: a bound on the gain
    short = jnp.concatenate([short_now[None], short_now & ~eye, short_now | eye]) & tm
    return raw, hq, zh, webmax, short


def _to_actions(ok: chex.Array, short_new: chex.Array) -> tuple[chex.Array, chex.Array]:
    """Outcomes ``ok [1 + 2K]`` onto the actions: ``(reserve [], options [K, L])`` (``short_new [K, L]``: whether
    target ``j`` is still short once the unit joins it by path ``k``)."""
    K = short_new.shape[0]
    return ok[0], jnp.where(short_new, ok[1 + K:, None], ok[1:1 + K, None])


def guard_mask(p: Params, scen: Scenario, der: Derived, g: Groups, i: chex.Array, after: chex.Array,
               later: chex.Array, short_now: chex.Array, short_new: chex.Array, remaining: int | None = None
               ) -> tuple[chex.Array, chex.Array]:
    """The guard for unit ``i``'s actions: ``(reserve_ok [], options_ok [K, L])``.

    Args:
        g: the groups before the step; ``after [N]`` the units assigned after ``i``; ``later [N, K, F]`` the
        scenario's :func:`wta_jax.env.later_table` (which pairs are allowed, their least ``web``);
        ``short_now [K]`` the short targets before the step; ``short_new [K, L]`` whether target ``j`` is
        still short once ``i`` joins it by path ``k``.
        remaining: optional, static: ``N - 1 - i``, the units still to come (see :func:`step_window`). Given,
        the endgame's programme runs over those units only (``2^remaining`` sets instead of ``2^R``), and not
        at all before the endgame, where its answer is not used; the masks are the same.
    """
    can_join, least_web = later[..., 0] > 0, later[..., LATER_WEB]
    N, K = can_join.shape
    ut = scen.unit_type[i]
    tm = scen.target_mask
    join = can_join & after[:, None]
    raw, hq, zh, webmax, short = _outcomes(g, der.Z[i], ut, short_now, tm)
    r = endgame_units(N, K)
    ok = jnp.ones((1 + 2 * K,), bool)
    if r < N - 1:  # some steps come before the endgame
        ok = conditions_hold(p, scen.target_fp, raw, hq, zh, webmax, short, join, der.Z, scen.unit_type)
    reserve_ok, options_ok = _to_actions(ok, short_new)
    window = step_window(N, K, remaining)
    if window is not None:
        w = slice(N - window, N)  # the window: the episode's last units
        unit = (der.Z[i], (ut == HQ).astype(jnp.float32), (ut == ZH).astype(jnp.float32))
        res_exact, web_limit = completion_exists(p, scen.target_fp, tm, g.raw, g.hqnum, g.zhnum, g.webmax, unit,
                                                 join[w], least_web[w], der.Z[w], scen.unit_type[w])
        # Exact only when every unit still to come is in the window (always, when the step is static).
        before = False if remaining is not None else i + 1 < N - r
        reserve_ok = reserve_ok & (res_exact | before)
        options_ok = options_ok & ((der.web[i] <= web_limit[:, None]) | before)
    return reserve_ok, options_ok


def step_window(n: int, k: int, remaining: int | None) -> int | None:
    """How many of an episode's last units the endgame's programme runs over at a step (``None``: it does not
    run). A traced step (``remaining=None``) runs it over the whole window of :func:`endgame_units` at every step
    (the units already assigned cannot join: the sets holding them never count) and uses its answer only in the
    endgame. A static ``remaining`` runs it over the last ``remaining`` units, and only in the endgame: before it,
    pass any number above ``R``; in it, any number from the units still to come (``N - 1 - i``) to ``R`` (the
    larger window gives the same answer for more work), so a ``lax.scan`` over several steps may pass its first
    step's (:func:`step_segments`).

    Example:
        >>> [step_window(7, 4, m) for m in (None, 6, 2, 0)]  # s1: every step is in the endgame
        [6, 6, 2, 0]
        >>> step_window(10, 4, 9), step_window(10, 4, 7)  # s2: the endgame is its last 7 units
        (None, 7)
    """
    r = endgame_units(n, k)
    if remaining is None or r == 0:
        return r if r > 0 else None
    if not 0 <= remaining <= n - 1:
        raise ValueError(f"remaining units {remaining} out of range for an episode of {n}")
    return remaining if remaining <= r else None


UNROLLED_WINDOWS = 2  # endgame steps with a window of their own; the work of a window of w units grows as 4^w


def step_segments(n: int, k: int) -> list[tuple[int, int, int]]:
    """``(first step, stop, remaining)`` runs of an episode's steps that can share one compiled step (one
    ``lax.scan``) with that static ``remaining`` (:func:`step_window`): the steps before the endgame, then the
    first :data:`UNROLLED_WINDOWS` endgame steps one by one (their windows hold most of the work), then the rest
    with the window of the first of them.

    Example:
        >>> step_segments(7, 4)  # s1: windows of 6 and 5 units, then 4 for the last five steps
        [(0, 1, 6), (1, 2, 5), (2, 7, 4)]
        >>> step_segments(10, 4)  # s2: two steps before the endgame
        [(0, 2, 9), (2, 3, 7), (3, 4, 6), (4, 10, 5)]
    """
    pre = n - 1 - endgame_units(n, k)
    out = [(0, pre, n - 1)] if pre > 0 else []
    t = pre
    while t < n:
        stop = t + 1 if t - pre < UNROLLED_WINDOWS else n
        out.append((t, stop, n - 1 - t))
        t = stop
    return out


def has_open_steps(n: int, k: int) -> bool:
    """Whether an episode of ``n`` units and ``k`` targets has steps before the exact endgame (where
    :func:`certified_mask` has something to add)."""
    return endgame_units(n, k) < n - 1


def certified_mask(p: Params, scen: Scenario, der: Derived, g: Groups, i: chex.Array, after: chex.Array,
                   later: chex.Array, short_now: chex.Array, short_new: chex.Array, remaining: int | None = None
                   ) -> tuple[chex.Array, chex.Array]:
    """Unit ``i``'s actions after which the largest-first rule still completes a covering
    (:func:`constructive_completion`): ``(reserve [], options [K, L])``; every action in the exact endgame (the
    guard is exact there). Arguments as :func:`guard_mask`'s.

    Before the endgame :func:`guard_mask` is sound but not complete: on s5 its greedy plans ended infeasible a
    third of the time. Preferring the certified actions (:meth:`wta_jax.env.AssignmentEnv.guarded_mask`) keeps a
    plan on a path to a covering one. It is not sound -- it can drop an action that could still end feasible --
    so it is only a preference, never the whole mask. ``remaining`` (optional, static, as :func:`guard_mask`'s):
    in the endgame, every action, computing nothing.
    """
    N, K = later.shape[:2]
    if remaining is not None and remaining <= endgame_units(N, K):
        return jnp.ones((), bool), jnp.ones(short_new.shape, bool)
    join = (later[..., 0] > 0) & after[:, None]
    raw, hq, _, _, short = _outcomes(g, der.Z[i], scen.unit_type[i], short_now, scen.target_mask)
    ok = constructive_completion(p, scen.target_fp, raw, hq, short, join, der.Z, scen.unit_type)
    ok = ok | (i + 1 >= N - endgame_units(N, K))  # the endgame is exact: nothing to prefer there
    return _to_actions(ok, short_new)
