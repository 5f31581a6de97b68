"""The cover guard (wta_jax.guard) against brute force over every completion, and guarded greedy planning."""
from __future__ import annotations

import itertools

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from reference import random_scenario_arrays, stack
from wta_jax.env import AssignmentEnv, make_env_data
from wta_jax import guard
from wta_jax.guard import disjoint_unions, endgame_units, over_sets, subsets
from wta_jax.model import cost_set, scenarios_from_set
from wta_jax.params import HQ, ZH, Params
from wta_jax.plan import SEGMENTED_FROM, greedy_batch, plan_set
from wta_jax.policy import Policy
from wta_jax.agents.gsppo import GsppoConfig

S1_TYPES = np.array([0, 1, 2, 2, 2, 3, 3])  # zh, hq, 3 zj, 2 bz


def tight_set(seed: int, count: int, types: np.ndarray, k: int, l: int, supply=(1.2, 1.1, 1.0, 1.2),
              share: float = 0.7):
    """Random scenarios with the model's firepower scaling (z_min sum Zs = ``share`` sum Z, 0.7 in docs/model.md
    section 6): coverage is tight."""
    rng = np.random.default_rng(seed)
    p = Params(supply=supply)
    scens = []
    for _ in range(count):
        sc = random_scenario_arrays(rng, len(types), k, l)
        sc["unit_type"] = types.copy()
        zs = rng.uniform(2, 6, size=k)
        sc["target_fp"] = zs * share * np.asarray(p.atk, float)[types].sum() / (p.z_min * zs.sum())
        scens.append(sc)
    data = make_env_data(scenarios_from_set(stack(scens)), p)
    return p, data


def covering_completion(p: Params, scen, der, target: np.ndarray, path: np.ndarray, i: int,
                        own_web: bool = True) -> bool:
    """Brute force: can units ``i+1..`` (each reserve or a target, by its least-web allowed path) cover every
    target, given ``target, path`` for units ``0..i``? ``own_web=False`` leaves unit ``i``'s link out of its
    group's zh gain (the bound an earlier guard made)."""
    n, k = target.shape[0], scen.target_fp.shape[0]
    allowed = np.asarray(der.allowed)
    Z, ut = np.asarray(der.Z), np.asarray(scen.unit_type)
    web = np.asarray(der.web)
    zs = np.asarray(scen.target_fp)
    least = np.where(allowed, web, np.inf).min(-1)  # [N, K]
    raw, hq, zh, wmax = (np.zeros(k) for _ in range(4))
    for u in range(i + 1):
        t = target[u]
        if t < 0:
            continue
        raw[t] += Z[u]
        hq[t] += ut[u] == HQ
        zh[t] += ut[u] == ZH
        if u < i or own_web:
            wmax[t] = max(wmax[t], web[u, t, path[u]])
    rest = list(range(i + 1, n))
    options = [[-1] + [t for t in range(k) if allowed[u, t].any()] for u in rest]
    combos = list(itertools.product(*options))
    c = np.asarray(combos, np.int64).reshape(len(combos), len(rest))  # [P, R]
    rawf, hqf, zhf, wf = (np.broadcast_to(x, (len(c), k)).copy() for x in (raw, hq, zh, wmax))  # [P, K]
    for r, u in enumerate(rest):
        sent = c[:, r:r + 1] == np.arange(k)
        rawf += sent * Z[u]
        hqf += sent * (ut[u] == HQ)
        zhf += sent * (ut[u] == ZH)
        wf = np.maximum(wf, np.where(sent, least[u], 0.0))
    F = rawf * (1 + p.hq_gain * hqf + p.zh_gain * (1 - wf) * zhf)
    ok = ((p.z_min * zs - F) / zs <= 1e-5) & (rawf <= p.z_max * zs + 1e-6)
    return bool(np.any(np.all(ok, -1)))


def random_states(env: AssignmentEnv, rng, count: int, steps):
    """States reached by random legal actions, at the given steps."""
    out = []
    reset, mask = jax.jit(env.reset_state), jax.jit(env.action_mask)
    step = jax.jit(lambda s, a: env.step_state(s, a)[0])
    for _ in range(count):
        state = reset(int(rng.integers(env.data.num_scenarios)))
        for _ in range(int(rng.choice(steps))):
            state = step(state, int(rng.choice(np.flatnonzero(np.asarray(mask(state))))))
        out.append(state)
    return out


def check_states(env: AssignmentEnv, states, exact: bool) -> tuple[int, int]:
    """Every action the guard (without the certificate's preference) masks has no covering completion
    (sound); with ``exact``, the guard keeps exactly the actions brute force finds a completion for. Returns
    (actions checked, masked)."""
    p, L = env.params, env.L
    guarded_fn, mask_fn = jax.jit(lambda s: env.guarded_mask(s, certify=False)), jax.jit(env.action_mask)
    checked = masked = 0
    for state in states:
        i = int(state.step)
        mask, guarded = np.asarray(mask_fn(state)), np.asarray(guarded_fn(state))
        chex.assert_shape(guarded, (1 + env.K * L,))
        assert not np.any(guarded & ~mask)  # the guard only removes actions
        scen = jax.tree_util.tree_map(lambda x: x[int(state.index)], env.data.scen)
        der = jax.tree_util.tree_map(lambda x: x[int(state.index)], env.data.der)
        target, path = np.asarray(state.target).copy(), np.asarray(state.path).copy()
        legal = np.flatnonzero(mask)
        truth = {}
        for a in legal:
            target[i], path[i] = (-1, 0) if a == 0 else ((a - 1) // L, (a - 1) % L)
            truth[a] = covering_completion(p, scen, der, target, path, i)
        for a in legal:
            assert guarded[a] or not truth[a], f"the guard masked action {a} at step {i} that can end feasible"
            if exact:
                expect = truth[a] if any(truth.values()) else True  # no action passes: the plain mask
                assert guarded[a] == expect, f"step {i}, action {a}: guard {guarded[a]}, brute force {expect}"
        checked += len(legal)
        masked += int(np.sum(mask & ~guarded))
    return checked, masked


def test_guard_tables():
    assert endgame_units(7, 4) == 6  # s1: the whole episode is exact
    assert [endgame_units(10, 6), endgame_units(20, 10), endgame_units(50, 20)] == [7, 6, 5]  # s2, s4, s5
    chex.assert_shape(subsets(4), (15, 4))
    chex.assert_shape(subsets(12), (13, 12))  # single targets and the whole set
    members = over_sets(jnp.eye(3, dtype=bool), jnp.logical_or, False)  # [8, 3]: which units each set holds
    assert members[5].tolist() == [True, False, True]  # set 5 = units 0 and 2
    assert over_sets(jnp.array([1.0, 2.0, 4.0]), jnp.add, 0.0).tolist() == list(range(8))  # set S sums to S
    # Static steps: the endgame's window, and the runs of steps a guarded rollout scans with one window.
    assert [guard.step_window(7, 4, m) for m in (None, 6, 3, 0)] == [6, 6, 3, 0]
    assert guard.step_window(10, 6, 8) is None and guard.step_window(10, 6, 7) == 7  # s2: steps 0-1 come before
    assert guard.step_segments(7, 4) == [(0, 1, 6), (1, 2, 5), (2, 7, 4)]
    assert guard.step_segments(10, 6) == [(0, 2, 9), (2, 3, 7), (3, 4, 6), (4, 10, 5)]
    with pytest.raises(ValueError, match="out of range"):
        guard.step_window(7, 4, 7)


@pytest.mark.parametrize("family", ["s1", "s2"])
def test_static_step_windows_give_the_traced_masks(family, monkeypatch):
    # A static count of the units still to come (or, in the endgame, any bound on it up to R) runs the endgame's
    # programme over fewer units and skips it before the endgame: the masks must be the traced step's, bit for bit.
    if family == "s1":
        p, data = tight_set(16, 8, S1_TYPES, 4, 3)
    else:  # s2-sized with a smaller window, so that steps 0-3 come before the endgame
        monkeypatch.setattr(guard, "DP_BUDGET", 20 * 4 ** 6)
        p, data = tight_set(17, 6, np.array([0, 1, 1, 2, 2, 2, 2, 3, 3, 3]), 6, 2)
    env = AssignmentEnv(p, data)
    r = endgame_units(env.N, env.K)
    traced = jax.jit(env.guard_masks)
    static = {m: jax.jit(lambda s, m=m: env.guard_masks(s, remaining=m)) for m in range(env.N)}
    compared = 0
    for state in random_states(env, np.random.default_rng(3), 24, range(env.N)):
        left = env.N - 1 - int(state.step)
        want = traced(state)
        if family == "s1":  # every bound in the endgame
            bounds = range(left, r + 1)
        else:  # the bound R in the endgame, and before it the count the scan of those steps passes (any above R)
            bounds = [r] if left <= r else [env.N - 1]
        for m in bounds:
            got = static[m](state)
            for w, g in zip(want, got):
                if w is None:
                    assert g is None
                else:
                    np.testing.assert_array_equal(np.asarray(g), np.asarray(w), err_msg=f"step {state.step}, {m}")
            compared += 1
    assert compared >= 24


@pytest.mark.parametrize("r", [0, 2, 5, 6, 7])  # one word and less, one word, two and four words
def test_disjoint_unions_and_closure_against_brute_force(r):
    rng = np.random.default_rng(r)
    n = 2 ** r
    f, g = rng.random((4, n)) < 0.3, rng.random(n) < 0.4  # 4 families and one, over the sets of r units
    unions = np.zeros_like(f)
    closure = np.zeros_like(f)
    for s in range(n):
        for t in range(n):
            if t & s == t:  # t is part of s
                unions[:, s] |= f[:, t] & g[s ^ t]
                closure[:, s] |= f[:, t]
    words = guard.pack_sets(jnp.asarray(f))
    chex.assert_shape(words, (4, max(1, n // 32)))
    np.testing.assert_array_equal(np.asarray(guard.unpack_sets(words, r)), f)
    np.testing.assert_array_equal(np.asarray(guard.unpack_sets(disjoint_unions(words, jnp.asarray(g)), r)), unions)
    np.testing.assert_array_equal(np.asarray(guard.unpack_sets(guard.subset_closure(words, r), r)), closure)
    assert r < 2 or (unions.any() and not unions.all())  # neither empty nor everything: the comparison can fail


def test_fewest_helpers_by_type_equals_sorting_the_units():
    # The count condition's "fewest units that make up a lack, largest first", counted by unit type, against
    # sorting every unit's firepower (what it replaced); needs at exact multiples of a type's firepower included.
    p = Params()
    rng = np.random.default_rng(4)
    for trial in range(64):
        n = int(rng.integers(1, 12))
        types = rng.integers(0, 4, n)
        join = rng.random((5, n, 3)) < 0.5  # [O, N, K]
        need = (rng.integers(-1, 13, (5, 3)) if trial % 2 else rng.uniform(-1, 25, (5, 3))).astype(np.float32)
        z = np.where(join, np.asarray(p.atk, np.float32)[types][None, :, None], 0.0)
        want = np.sum(np.cumsum(-np.sort(-z, axis=1), 1) < need[:, None, :], 1) + 1.0
        got = guard.fewest_helpers(p, jnp.asarray(need), jnp.asarray(join), jnp.asarray(types))
        np.testing.assert_array_equal(np.asarray(got), want, err_msg=f"trial {trial}")


def test_guard_is_exact_on_s1_sized_episodes():
    p, data = tight_set(11, 12, S1_TYPES, 4, 3)
    env = AssignmentEnv(p, data)
    checked, masked = check_states(env, random_states(env, np.random.default_rng(0), 24, range(7)), exact=True)
    assert masked > 0.05 * checked  # the guard does bind on these scenarios (the test is not vacuous)


def test_guard_counts_the_current_units_own_link():
    # A state (found by searching random states) where one action can end feasible only if the unit's own
    # link is left out of its group's zh gain: the guard must mask it (an earlier guard did not).
    p, data = tight_set(15, 24, S1_TYPES, 4, 3)
    env = AssignmentEnv(p, data)
    state = random_states(env, np.random.default_rng(15), 32, [4, 5])[31]
    i = int(state.step)
    scen = jax.tree_util.tree_map(lambda x: x[int(state.index)], env.data.scen)
    der = jax.tree_util.tree_map(lambda x: x[int(state.index)], env.data.der)
    guarded = np.asarray(jax.jit(env.guarded_mask)(state))
    decided = []
    for a in np.flatnonzero(np.asarray(env.action_mask(state))):
        target, path = np.asarray(state.target).copy(), np.asarray(state.path).copy()
        target[i], path[i] = (a - 1) // env.L, (a - 1) % env.L
        if a and covering_completion(p, scen, der, target, path, i, own_web=False):
            decided.append((a, covering_completion(p, scen, der, target, path, i)))
    assert any(not truth for _, truth in decided)  # the own link decides here
    for a, truth in decided:
        assert guarded[a] == truth, f"action {a}: guard {guarded[a]}, brute force {truth}"


def test_guard_is_sound_before_the_endgame(monkeypatch):
    # A smaller exact window than the default, so that an s2-sized episode (10 units, 6 targets) has steps 0-3
    # guarded by the count / force / room conditions alone, where brute force is still affordable.
    monkeypatch.setattr(guard, "DP_BUDGET", 20 * 4 ** 6)
    types = np.array([0, 1, 1, 2, 2, 2, 2, 3, 3, 3])  # s2's units
    p, data = tight_set(12, 6, types, 6, 2)
    env = AssignmentEnv(p, data)
    assert endgame_units(env.N, env.K) == 5
    checked, masked = check_states(env, random_states(env, np.random.default_rng(1), 6, [3]), exact=False)
    assert masked > 0 and checked > 0


def test_certified_actions_end_feasible_before_the_endgame(monkeypatch):
    # The largest-first certificate is a sufficient condition: every action it certifies has a covering
    # completion (brute force), it keeps only guarded actions, and it never empties a non-empty guarded mask.
    monkeypatch.setattr(guard, "DP_BUDGET", 20 * 4 ** 6)  # s2-sized episodes with steps 0-3 before the endgame
    types = np.array([0, 1, 1, 2, 2, 2, 2, 3, 3, 3])
    p, data = tight_set(14, 6, types, 6, 2)
    env = AssignmentEnv(p, data)
    masks = jax.jit(env.guard_masks)
    certified_count = narrowed = 0
    for state in random_states(env, np.random.default_rng(2), 8, [3]):
        i = int(state.step)
        mask, guarded, certified = (np.asarray(x) for x in masks(state))
        assert not np.any(certified & ~guarded)
        final = np.asarray(jax.jit(env.guarded_mask)(state))
        np.testing.assert_array_equal(final, certified if certified.any() else (guarded if guarded.any() else mask))
        scen = jax.tree_util.tree_map(lambda x: x[int(state.index)], env.data.scen)
        der = jax.tree_util.tree_map(lambda x: x[int(state.index)], env.data.der)
        target, path = np.asarray(state.target).copy(), np.asarray(state.path).copy()
        for a in np.flatnonzero(certified):
            target[i], path[i] = (-1, 0) if a == 0 else ((a - 1) // env.L, (a - 1) % env.L)
            assert covering_completion(p, scen, der, target, path, i), (
                f"step {i}: action {a} was certified but no covering completion exists")
        certified_count += int(certified.sum())
        narrowed += int(certified.any() and (guarded & ~certified).any())
    assert certified_count > 0 and narrowed > 0  # the certificate certifies, and it does narrow the guard


def test_certificate_changes_nothing_on_s1_sized_episodes():
    p, data = tight_set(11, 4, S1_TYPES, 4, 3)
    env = AssignmentEnv(p, data)
    shapes = jax.eval_shape(lambda i: env.guard_masks(env.reset_state(i)), 0)
    assert shapes[2] is None  # the whole episode is the exact endgame


@pytest.fixture(scope="module")
def s1_random_policy():
    p, data = tight_set(13, 24, S1_TYPES, 4, 3)
    cfg = GsppoConfig(hidden=16)
    env = AssignmentEnv(p, data)
    obs = jax.jit(jax.vmap(env.reset_to))(jnp.arange(1))[1]
    net = cfg.network()
    params = jax.jit(net.init)(jax.random.PRNGKey(5), net.initial_carry(1), obs, jnp.ones((1,), bool))
    return Policy(cfg, params), p, data


def test_guarded_greedy_plans_are_feasible_where_a_plan_is(s1_random_policy):
    policy, p, data = s1_random_policy
    plain = plan_set(policy, p, data, guard=False)
    guarded = plan_set(policy, p, data)  # guard=True is the default
    f_plain = cost_set(data.scen, data.der, p, *map(jnp.asarray, plain))
    f_guard = cost_set(data.scen, data.der, p, *map(jnp.asarray, guarded))
    none = jnp.full((7,), -1), jnp.zeros((7,), jnp.int32)
    possible = np.array([covering_completion(p, jax.tree_util.tree_map(lambda x: x[s], data.scen),
                                             jax.tree_util.tree_map(lambda x: x[s], data.der),
                                             np.asarray(none[0]), np.asarray(none[1]), -1)
                         for s in range(data.num_scenarios)])
    assert possible.sum() > 0.8 * len(possible)
    assert np.all(np.asarray(f_guard.feasible)[possible])  # exact for s1: every plan that can be feasible is
    assert np.asarray(f_plain.feasible)[possible].mean() < 1.0  # an untrained policy alone is not
    ok = np.asarray(f_plain.feasible)  # where the plain plan was feasible the guard changed nothing
    np.testing.assert_array_equal(guarded[0][ok], plain[0][ok])


def test_lazy_guard_equals_guarding_every_episode(s1_random_policy):
    # On s1 every step is the exact endgame: re-running only the plans that end infeasible (what plan_set does
    # where episodes have steps before it) gives the plans of guarding every episode (what it does on s1).
    from wta_jax.plan import _guarded_greedy

    policy, p, data = s1_random_policy
    index = jnp.arange(data.num_scenarios)
    t, q, ok = (np.array(x) for x in greedy_batch(policy.config, p, policy.params, data, index, False))  # writable
    assert 0 < (~ok).sum() < ok.size  # some plans are re-run, some kept
    _guarded_greedy(policy, p, data, np.asarray(index), t, q, ok)
    t_all, q_all, feasible = greedy_batch(policy.config, p, policy.params, data, index, True)
    np.testing.assert_array_equal(t, np.asarray(t_all))
    np.testing.assert_array_equal(q, np.asarray(q_all))
    t_set, q_set = plan_set(policy, p, data)
    np.testing.assert_array_equal(t_set, t)
    np.testing.assert_array_equal(q_set, q)


def test_guard_reruns_only_infeasible_plans_where_episodes_open_before_the_endgame():
    # s2-sized episodes (10 units, 6 targets): steps 0-1 come before the exact endgame, where the guard's
    # preference for certified actions can change a plan that would have ended feasible. plan_set keeps every
    # plan the policy made feasible on its own and re-runs the others with the guard.
    types = np.array([0, 1, 1, 2, 2, 2, 2, 3, 3, 3])
    p, data = tight_set(16, 16, types, 6, 2)
    assert guard.has_open_steps(10, 6)
    env = AssignmentEnv(p, data)
    obs = jax.jit(jax.vmap(env.reset_to))(jnp.arange(1))[1]
    cfg = GsppoConfig(hidden=16)
    net = cfg.network()
    policy = Policy(cfg, jax.jit(net.init)(jax.random.PRNGKey(6), net.initial_carry(1), obs, jnp.ones((1,), bool)))
    index = jnp.arange(data.num_scenarios)
    t0, q0, ok = (np.asarray(x) for x in greedy_batch(cfg, p, policy.params, data, index, False))
    t_all, q_all, _ = (np.asarray(x) for x in greedy_batch(cfg, p, policy.params, data, index, True))
    assert 0 < ok.sum() < ok.size  # some plans kept, some re-run
    t, q = plan_set(policy, p, data)
    np.testing.assert_array_equal(t, np.where(ok[:, None], t0, t_all))
    np.testing.assert_array_equal(q, np.where(ok[:, None], q0, q_all))


def test_guarded_reruns_pad_to_few_sizes():
    from wta_jax.plan import padded_size

    assert [padded_size(n) for n in (1, 3, 5, 7, 82, 97)] == [1, 3, 6, 8, 96, 128]
    sizes = [padded_size(n) for n in range(1, 513)]
    assert all(n <= s <= max(n, 1.5 * n) for n, s in zip(range(1, 513), sizes))  # at most a third wasted
    assert len(set(sizes)) <= 2 * 9 + 1  # about twice the powers of two up to 512


def test_segmented_guarded_rollouts_give_the_same_plans(s1_random_policy):
    # Large batches run a guarded rollout in a few scans (static windows), small ones in one: the same plans.
    policy, p, data = s1_random_policy
    idx = jnp.arange(data.num_scenarios)
    assert data.num_scenarios < SEGMENTED_FROM  # the default here is one scan
    one = greedy_batch(policy.config, p, policy.params, data, idx, True)
    few = greedy_batch(policy.config, p, policy.params, data, idx, True, True)
    for a, b in zip(one, few):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
