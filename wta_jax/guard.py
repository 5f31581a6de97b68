"""The cover guard: which actions still leave a plan in which every target can be covered.

A plan is feasible only when every target ``j`` ends with ``F_j >= z_min Zs[j]`` and ``raw_j <= z_max Zs[j]``
(docs/model.md section 4). Whether the units still to come *can* achieve that is bin covering (NP-hard), so the
guard combines two tests, each of them *sound*: an action it masks can never end in a feasible plan. When a
feasible completion exists some action passes (the environment falls back to its ordinary mask otherwise).

Unit ``u`` *can join* target ``t`` when it is assigned after the current unit, has an allowed path to ``t``
and ``raw_t + Z_u <= z_max Zs[t]``. ``g_t`` bounds the gain factor ``F / raw`` that ``t``'s group can still
reach: the hq and zh it has, plus every one that can join it, the zh's links no worse than the group's
longest so far.

**Endgame: exact.** When every unit still to come lies among the episode's last ``R`` units, the guard
decides exactly whether they can cover every target: a covering completion gives each target ``t`` its own
subset ``S_t`` of those units that covers it, so a dynamic programme over the targets, its state the set of
units used so far (``2^R`` states, each step a union of disjoint sets, on bitsets: :func:`disjoint_unions`),
finds one when one exists. ``R`` is the largest with ``K (K + 1) 4^R <= DP_BUDGET``, at most ``N - 1``: 6
units for s1 (every step of an episode is exact), 7 for s2 (steps 2-9 of 10), 6 for s4, 5 for s5. (The
budget was set for a float programme whose work grew so; on bitsets a step costs a tenth of that or less,
and larger budgets gave the shipped policy's held-out greedy plans the same gaps and feasibility.)
The later units' links enter each group's zh gain by their best allowed path; the current unit's own link
by the path of the action: for each target the programme finds the longest link it can bring and still end
covered (:func:`completion_exists`), so the endgame is exact per action. (Leaving the own link out lets a
greedy plan end short of covering a target through it.)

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
*largest-first rule* (docs/model.md section 6's check) still completes a covering -- a sufficient condition -- and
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


# The endgame's sets of R units are numbered 0 .. 2^R - 1: set S holds unit u when bit u of S is set (so the
# union of disjoint sets is their sum, and the complement of S is 2^R - 1 - S).


def over_sets(x: chex.Array, combine, empty) -> chex.Array:
    """``x [R, ...]`` per unit, combined (``combine``, an associative elementwise function, ``empty`` its
    identity) over each of the ``2^R`` sets of units, in their numbering: ``[2^R, ...]``. By doubling, unit by
    unit (no ``[2^R, R, ...]`` table to reduce).

    Example:
        >>> over_sets(jnp.array([1.0, 2.0]), jnp.add, 0.0).tolist()  # {}, {0}, {1}, {0, 1}
        [0.0, 1.0, 2.0, 3.0]
    """
    table = jnp.full((1, *x.shape[1:]), empty, x.dtype)
    for u in range(x.shape[0]):  # sets holding unit u follow those without it
        table = jnp.concatenate([table, combine(table, x[u])])
    return table


WORD = 32  # sets per word of a family's bitset


def _words(r: int) -> tuple[int, int]:
    """``(W, per)``: a family of sets of ``r`` units is ``W`` uint32 words of ``per`` sets each."""
    per = min(2 ** r, WORD)
    return 2 ** r // per, per


def pack_sets(member: chex.Array) -> chex.Array:
    """A family of sets of ``R`` units as a bitset: ``member [..., 2^R]`` bool -> ``[..., W]`` uint32 (set ``S``
    is bit ``S % 32`` of word ``S // 32``; :func:`_words`)."""
    w, per = _words(int(np.log2(member.shape[-1])))
    bits = member.reshape(*member.shape[:-1], w, per).astype(jnp.uint32) << jnp.arange(per, dtype=jnp.uint32)
    return jnp.sum(bits, -1, dtype=jnp.uint32)  # distinct bits: the sum is their union


def unpack_sets(words: chex.Array, r: int) -> chex.Array:
    """:func:`pack_sets`' inverse: ``[..., W]`` uint32 -> ``[..., 2^r]`` bool."""
    _, per = _words(r)
    bits = (words[..., None] >> jnp.arange(per, dtype=jnp.uint32)) & jnp.uint32(1)
    return bits.reshape(*words.shape[:-1], 2 ** r).astype(bool)


@functools.lru_cache(maxsize=None)
def _apart(per: int) -> np.ndarray:
    """``[per]`` uint32: for each ``u``, the bits ``s < per`` of a word with ``s & u == 0``."""
    s = np.arange(per)
    return ((((s[None, :] & s[:, None]) == 0) << s[None, :]).sum(-1)).astype(np.uint32)


def _or_words(x: chex.Array, axis: int) -> chex.Array:
    return jax.lax.reduce(x, np.uint32(0), jax.lax.bitwise_or, (axis % x.ndim,))


def disjoint_unions(f: chex.Array, g: chex.Array) -> chex.Array:
    """The family of sets ``T | U`` over the disjoint ``T`` of ``f`` and ``U`` of ``g`` (the existence version of
    subset convolution): ``f [..., W]`` a bitset (:func:`pack_sets`), ``g [..., 2^R]`` bool; they broadcast.

    By word-wide shifts: a set ``U = 32 c + u`` moves each set ``32 w + s`` of ``f`` with ``w & c == 0`` and
    ``s & u == 0`` to ``32 (w | c) + (s | u)``, that is the bits ``_apart[u]`` of word ``w``, shifted by ``u``, to
    word ``w | c``. About ``2^R W`` integer operations per family, where the float subset convolution by ranked
    matrix products it replaced took ``(R + 1) 4^R`` multiply-adds (the guard's main cost).

    Example:
        >>> # sets of two units {}, {0}, {1}, {0, 1}: f = {{}, {0}}, g = {{1}, {0, 1}}
        >>> f = pack_sets(jnp.array([True, True, False, False]))
        >>> unpack_sets(disjoint_unions(f, jnp.array([False, False, True, True])), 2).tolist()
        [False, False, True, True]
    """
    w, per = _words(int(np.log2(g.shape[-1])))
    shifts = jnp.arange(per, dtype=jnp.uint32)
    apart = jnp.asarray(_apart(per))
    shifted = (f[..., None, :] & apart[:, None]) << shifts[:, None]  # [..., per (u), W]: f moved by each u
    out = [None] * w
    for c in range(w):
        moved = _or_words(jnp.where(g[..., c * per:(c + 1) * per, None], shifted, jnp.uint32(0)), -2)
        for word in range(w):
            if word & c == 0:
                out[word | c] = moved[..., word] if out[word | c] is None else out[word | c] | moved[..., word]
    return jnp.stack(out, -1)


def subset_closure(f: chex.Array, r: int) -> chex.Array:
    """The family of the sets that hold some set of ``f`` (``[..., W]`` bitsets of sets of ``r`` units): ``r``
    rounds of "add unit ``b``" to every set without it.

    Example:
        >>> unpack_sets(subset_closure(pack_sets(jnp.array([False, True, False, False])), 2), 2).tolist()
        [False, True, False, True]
    """
    w, per = _words(r)
    words = [f[..., i] for i in range(w)]
    for b in range(r):
        if 1 << b < per:  # within a word
            clear = np.uint32(sum(1 << s for s in range(per) if not s >> b & 1))
            words = [x | ((x & clear) << np.uint32(1 << b)) for x in words]
        else:  # across words
            d = (1 << b) // per
            words = [x | words[i - d] if i & d else x for i, x in enumerate(words)]
    return jnp.stack(words, -1)


def _gain_bound(p: Params, hq, zh, webmax, join, unit_type):
    """``g_t`` of every outcome, ``[O, K]``, from the groups ``hq, zh, webmax [O, K]`` and ``join [O, N, K]``."""
    joinf = join.astype(jnp.float32)
    hq_more = jnp.einsum("onk,n->ok", joinf, (unit_type == HQ).astype(jnp.float32))
    zh_more = jnp.einsum("onk,n->ok", joinf, (unit_type == ZH).astype(jnp.float32))
    return 1.0 + p.hq_gain * (hq + hq_more) + p.zh_gain * (1.0 - webmax) * (zh + zh_more)


def fewest_helpers(p: Params, need: chex.Array, join: chex.Array, unit_type: chex.Array) -> chex.Array:
    """The fewest of the units that can join each target whose raw firepower reaches ``need``, largest first:
    ``[O, K]`` (``need [O, K]``, ``join [O, N, K]``, ``unit_type [N]``); ``N + 1`` where all of them fall short.

    The same as ``1 + #{m : the m largest fall short}`` over the units sorted by firepower, but a unit's ``Z`` is
    its type's ``atk`` (docs/model.md section 1), so it counts by type, largest first: a sort and a cumulative sum
    over the units (on XLA's CPU a sort network and an ``N^2`` window sum) were most of the guard's time on s5.
    Where a count is an integer only within float rounding it takes the smaller (the count condition stays sound).
    """
    n = join.shape[1]
    types = len(p.atk)
    of_type = jnp.einsum("onk,nt->otk", join.astype(jnp.float32),
                         (unit_type[:, None] == jnp.arange(types)).astype(jnp.float32))  # [O, T, K] (a product)
    fewest, total, counted = jnp.ones(need.shape), jnp.zeros(need.shape), jnp.zeros(need.shape)
    for t in sorted(range(types), key=lambda t: -p.atk[t]):
        if not p.atk[t] > 0:
            continue  # units without firepower come last, with the units that cannot join
        units = of_type[:, t]  # [O, K]
        # Of this type's units, the j-th leaves the sum short while total + j atk < need.
        fewest = fewest + jnp.clip(jnp.ceil((need - total) / p.atk[t] - 1e-4) - 1.0, 0.0, units)
        total, counted = total + units * p.atk[t], counted + units
    return fewest + jnp.where(total < need, n - counted, 0.0)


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
    fewest = fewest_helpers(p, lack - 1e-6 * zs, join, unit_type)
    units = jnp.where(short, jnp.where(lack > 0, fewest, 1.0), 0.0)  # [O, K] more units each target needs

    k = zs.shape[-1]
    sub = jnp.asarray(subsets(k))  # [P, K]
    active = jnp.einsum("pk,ok->op", sub, 1.0 - short.astype(jnp.float32)) == 0  # [O, P] subsets of S
    joinf = join.astype(jnp.float32)  # helpers counted as products with ones: ~10 % faster than sums (s5, CPU)
    if k <= ALL_SUBSETS_UP_TO:  # the units that can join one of the subset's targets: [O, P, N]
        helpers = (jnp.einsum("pk,onk->opn", sub, joinf) > 0).astype(jnp.float32)
        n_help, z_help = jnp.einsum("opn,n->op", helpers, jnp.ones_like(Z)), jnp.einsum("opn,n->op", helpers, Z)
    else:  # the single targets, then all of them (subsets' rows): no [O, P, N] table
        anyone = jnp.any(join, -1).astype(jnp.float32)  # [O, N]
        n_help = jnp.concatenate([jnp.einsum("onk,n->ok", joinf, jnp.ones_like(Z)), anyone.sum(-1, keepdims=True)], -1)
        z_help = jnp.concatenate([jnp.einsum("onk,n->ok", joinf, Z), (anyone @ Z)[:, None]], -1)
    count_ok = n_help >= jnp.einsum("pk,ok->op", sub, units)
    force_ok = jnp.einsum("pk,ok->op", sub, lack) <= z_help + 1e-6 * jnp.sum(zs)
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
    # Per set of units: raw firepower, hq and zh counts [2^R]; whether every unit of
    # it can join t, and the longest least-web link among them [2^R, K] (0 for the empty set).
    raw_s, hq_s, zh_s = over_sets(jnp.stack([Z, (unit_type == HQ).astype(jnp.float32),
                                             (unit_type == ZH).astype(jnp.float32)], -1), jnp.add, 0.0).T
    fits = over_sets(join, jnp.logical_and, True)
    web_set = jnp.maximum(webmax, over_sets(web, jnp.maximum, 0.0))
    empty = jnp.arange(2 ** r)[:, None] == 0

    # Without the current unit: does the set, added to t's group, cover t within z_max?
    rf = raw + raw_s[:, None]
    gain = 1.0 + p.hq_gain * (hq + hq_s[:, None]) + p.zh_gain * (1.0 - web_set) * (zh + zh_s[:, None])
    ok = ((p.z_min * zs - rf * gain) / zs <= 1e-5) & (rf <= p.z_max * zs + 1e-6)
    without = fits & jnp.where(tm, ok, empty)  # [2^R, K]; a padded target takes no units

    # With it: the threshold T_S on the group's longest link (+inf where no zh gain is involved).
    rf = raw + unit[0] + raw_s[:, None]
    h, z = hq + unit[1] + hq_s[:, None], zh + unit[2] + zh_s[:, None]
    need = (p.z_min * zs - 1e-5 * zs) / rf - 1.0 - p.hq_gain * h  # what the zh term must add to the gain
    limit = jnp.where(z > 0, 1.0 - need / (p.zh_gain * jnp.maximum(z, 1.0)), jnp.where(need <= 0, jnp.inf, -jnp.inf))
    usable = fits & tm & (rf <= p.z_max * zs + 1e-6) & (web_set <= limit)
    limit = jnp.where(usable, limit, -jnp.inf)  # [2^R, K]

    # Bitsets of the sets of units that can cover targets 0..t-1 (before[t]) and t+1..K-1 (after[t + 1]), each
    # target by a part of its own; every target but j: before[j] and after[j + 1] on disjoint parts (3K unions
    # of one family, where a programme per left-out target takes K (K + 1)).
    w = _words(r)[0]
    empty_family = jnp.zeros((w,), jnp.uint32).at[0].set(1)  # {{}}
    before, after = [empty_family], [empty_family]
    for t in range(k):  # K is static and small
        before.append(disjoint_unions(before[-1], without[:, t]))
        after.insert(0, disjoint_unions(after[0], without[:, k - 1 - t]))
    all_but = disjoint_unions(jnp.stack(before[:k]), unpack_sets(jnp.stack(after[1:]), r))  # [K, W]
    # rest[j, S]: some set of the units outside S covers every target but j (the closure at S's complement).
    rest = unpack_sets(subset_closure(all_but, r), r)[:, ::-1]  # [K, 2^R]
    return jnp.any(before[k] != 0), jnp.max(jnp.where(rest.T, limit, -jnp.inf), 0)


def constructive_completion(p: Params, zs, raw, hq, short, join, Z, unit_type) -> chex.Array:
    """Whether the *largest-first rule* covers every short target: ``[O]`` bool per outcome. A sufficient
    condition (the rule's assignment is a covering completion), unlike :func:`conditions_hold`'s necessary ones.

    The rule (docs/model.md section 6's check that every scenario has a feasible plan): the units still to come,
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
