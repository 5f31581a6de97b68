"""Decoding beyond greedy: multi-start over unit orders, polishing by local search, padded mixed-size sets, and
training on several sets at once."""
from __future__ import annotations

import json
import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wta_jax.preprocessing.scenarios import generate_set, write_set
from wta_jax.cli import main as wta_main
from wta_jax.training.pipeline import training_data
from wta_jax.env import AssignmentEnv, make_env_data
from wta_jax.io import WtaFileError, set_params
from wta_jax.model import cost, cost_set, scenarios_from_set, slice_tree
from wta_jax.plan import _to_set_order, plan_set, polish, reorder_units, unit_orders
from wta_jax.policy import load_policy
from wta_jax.rounds import while_time_left


@pytest.fixture(scope="module")
def larger(zug_ctx, params):
    """A second set on the same map with more units, targets and paths: 5 units, 4 targets, 7 paths."""
    return generate_set(zug_ctx, "s1", 2, 8, params, units=5, targets=4, paths=7, progress=False)


@pytest.fixture(scope="module")
def policy():
    return load_policy()


def _figures(p, data, t, q):
    f = cost_set(data.scen, data.der, p, jnp.asarray(t), jnp.asarray(q))
    return np.asarray(f.J), np.asarray(f.feasible)


def _replay_is_legal(p, data, t, q) -> bool:
    """Every unit's action is legal when the plan is replayed in the set's order (the environment's masks)."""
    env = AssignmentEnv(p, data)

    @jax.jit
    def legal(s, actions):
        state, obs = env.reset_to(s)

        def body(carry, a):
            state, obs = carry
            ok = obs.action_mask[a]
            state, obs, _, _, _ = env.step(state, a)
            return (state, obs), ok

        return jax.lax.scan(body, (state, obs), actions)[1].all()

    actions = np.where(t < 0, 0, 1 + t * env.L + q).astype(np.int32)
    return all(bool(legal(jnp.int32(s), jnp.asarray(actions[s]))) for s in range(data.num_scenarios))


def test_unit_orders_are_permutations_within_types_and_keep_padding_last():
    ut = jnp.array([[0, 1, 2, 2, 2, 3, 2], [0, 2, 2, 3, 3, 2, 2]])
    mask = jnp.array([[True] * 7, [True] * 5 + [False] * 2])
    for orders in ("type", "any"):
        perm = np.asarray(unit_orders(jax.random.PRNGKey(0), ut, mask, 6, orders))
        assert perm.shape == (2, 6, 7)
        np.testing.assert_array_equal(perm[:, 0], np.broadcast_to(np.arange(7), (2, 7)))  # order 0: the set's
        for b in range(2):
            for o in range(6):
                assert sorted(perm[b, o]) == list(range(7))
                np.testing.assert_array_equal(perm[1, o, 5:], [5, 6])  # padding stays last
                if orders == "type" and o > 0:  # order 0 is the set's own
                    types = np.asarray(ut[b])[perm[b, o][: int(mask[b].sum())]]
                    assert np.all(np.diff(types) >= 0)  # zh, hq, zj, bz
    any_perm = np.asarray(unit_orders(jax.random.PRNGKey(0), ut, mask, 16, "any"))
    assert any(np.any(np.diff(np.asarray(ut[0])[any_perm[0, o]]) < 0) for o in range(16))  # types mixed


def test_reordered_units_give_the_same_cost(zug_env):
    p, data = zug_env
    n = data.scen.unit_type.shape[1]
    perm = jnp.asarray(np.stack([np.random.default_rng(s).permutation(n) for s in range(data.num_scenarios)]))
    mini = reorder_units(data, jnp.arange(data.num_scenarios), perm)
    rng = np.random.default_rng(1)
    for s in range(data.num_scenarios):
        allowed = np.asarray(mini.der.allowed[s])
        t = np.full(n, -1, np.int32)
        q = np.zeros(n, np.int32)
        for i in range(n):  # a random plan in the new order, on allowed paths
            opts = np.argwhere(allowed[i])
            if len(opts) and rng.random() < 0.8:
                t[i], q[i] = opts[rng.integers(len(opts))]
        j_new = float(cost(slice_tree(mini.scen, s), slice_tree(mini.der, s), p, jnp.asarray(t), jnp.asarray(q)).J)
        back_t = _to_set_order(jnp.asarray(t)[None], perm[s][None])[0]
        back_q = _to_set_order(jnp.asarray(q)[None], perm[s][None])[0]
        j_old = float(cost(slice_tree(data.scen, s), slice_tree(data.der, s), p, back_t, back_q).J)
        assert j_new == pytest.approx(j_old, rel=1e-5)


def test_multi_start_plans_are_legal_and_never_worse_than_greedy(zug_env, policy):
    p, data = zug_env
    t1, q1 = plan_set(policy, p, data)
    j1, f1 = _figures(p, data, t1, q1)
    for kw in (dict(starts=6, orders="any"), dict(starts=6, orders="type"), dict(starts=6, samples=4)):
        t, q = plan_set(policy, p, data, key=jax.random.PRNGKey(3), **kw)
        j, f = _figures(p, data, t, q)
        assert _replay_is_legal(p, data, t, q)
        assert np.all(f >= f1)  # feasible wherever the (guarded) greedy plan is
        assert np.all(j[f1] <= j1[f1] + 1e-6)
    # The same key gives the same plans.
    a = plan_set(policy, p, data, key=jax.random.PRNGKey(3), starts=6)
    b = plan_set(policy, p, data, key=jax.random.PRNGKey(3), starts=6)
    np.testing.assert_array_equal(a[0], b[0])


def test_polish_never_worsens_and_keeps_its_budget(zug_env, policy):
    p, data = zug_env
    t0, q0 = plan_set(policy, p, data, guard=False)
    j0, f0 = _figures(p, data, t0, q0)
    idx = jnp.arange(data.num_scenarios)
    t, q, rounds = polish(p, data, idx, t0, q0, jax.random.PRNGKey(0), kicks=4, chains=4)
    assert rounds == 1  # a kick budget: one round
    j, f = _figures(p, data, t, q)
    assert np.all(f >= f0) and np.all(j[f0] <= j0[f0] + 1e-6)
    assert _replay_is_legal(p, data, t, q)
    # A time budget shorter than one round still runs exactly one (the first always runs), never more.
    _, _, rounds = polish(p, data, idx, t0, q0, jax.random.PRNGKey(0), kicks=4, chains=4, seconds=1e-9)
    assert rounds == 1
    tp, qp = plan_set(policy, p, data, polish_kicks=4, polish_chains=4)
    jp, fp = _figures(p, data, tp, qp)
    tg, qg = plan_set(policy, p, data)
    jg, fg = _figures(p, data, tg, qg)
    assert np.all(fp >= fg) and np.all(jp[fg] <= jg[fg] + 1e-6)
    with pytest.raises(ValueError, match="polish time must be positive"):
        plan_set(policy, p, data, polish_seconds=0.0)


def test_rounds_stop_before_the_time_runs_out(monkeypatch):
    import wta_jax.rounds as rounds

    clock = [0.0]
    monkeypatch.setattr(rounds, "time", types.SimpleNamespace(perf_counter=lambda: clock[0]))

    def step(i, state):  # a round of one second that records its number
        clock[0] += 1.0
        return state + [i]

    assert while_time_left(step, [], None) == ([0], 1)  # no limit: one round
    assert while_time_left(step, [], None, min_rounds=3) == ([0, 1, 2], 3)
    assert while_time_left(step, [], 3.5) == ([0, 1, 2], 3)  # a fourth would end at 4 s
    assert while_time_left(step, [], 0.5) == ([0], 1)  # the first always runs


def test_time_limited_drawing_is_never_worse_than_one_round(zug_env, policy):
    p, data = zug_env
    key = jax.random.PRNGKey(5)
    for kw in (dict(starts=4, samples=4),):  # the multi-start test's sizes: its programs are compiled
        t1, q1 = plan_set(policy, p, data, key=key, **kw)
        t, q = plan_set(policy, p, data, key=key, sample_seconds=0.05, **kw)
        j1, f1 = _figures(p, data, t1, q1)
        j, f = _figures(p, data, t, q)
        assert _replay_is_legal(p, data, t, q)
        assert np.all(f >= f1) and np.all(j[f1] <= j1[f1] + 1e-6)  # round 0 is the single round's plan
    with pytest.raises(ValueError, match="sampling time must be positive"):
        plan_set(policy, p, data, samples=2, sample_seconds=0.0)
    with pytest.raises(ValueError, match="needs --samples or --starts"):
        plan_set(policy, p, data, sample_seconds=1.0)


def test_a_scenario_plans_the_same_alone_and_padded_in_a_mixed_batch(zug_set, larger, policy):
    p = set_params(zug_set)
    alone = make_env_data(scenarios_from_set(zug_set), p)
    mixed_arrays = training_data([zug_set, larger])
    mixed = make_env_data(scenarios_from_set(mixed_arrays), p)
    s, n, k, l = zug_set["path_valid"].shape
    assert mixed.scen.path_valid.shape[1:] == (5, 4, 7)
    ta, qa = plan_set(policy, p, alone)
    tm, qm = plan_set(policy, p, mixed)
    np.testing.assert_array_equal(tm[:s, :n], ta)
    np.testing.assert_array_equal(qm[:s, :n], qa)
    assert np.all(tm[:s, n:] == -1)  # padded units stay in reserve
    ja, _ = _figures(p, alone, ta, qa)
    jm, _ = _figures(p, mixed, tm, qm)
    np.testing.assert_allclose(jm[:s], ja, rtol=1e-6)
    # The masks along the greedy plan: the real slots equal, the padded ones closed.
    env_a, env_m = AssignmentEnv(p, alone), AssignmentEnv(p, mixed)
    reset_a, step_a = jax.jit(env_a.reset_to), jax.jit(env_a.step)
    reset_m, step_m = jax.jit(env_m.reset_to), jax.jit(env_m.step)
    for sc in range(s):
        sa, oa = reset_a(jnp.int32(sc))
        sm, om = reset_m(jnp.int32(sc))
        for i in range(5):
            mm = np.asarray(om.action_mask)
            if i < n:
                ma = np.asarray(oa.action_mask)
                real = np.zeros((4, 7), bool)
                real[:k, :l] = ma[1:].reshape(k, l)
                np.testing.assert_array_equal(mm[1:].reshape(4, 7), real)
                assert mm[0] == ma[0]
                a = 0 if ta[sc, i] < 0 else 1 + ta[sc, i] * l + qa[sc, i]
                am = 0 if ta[sc, i] < 0 else 1 + ta[sc, i] * 7 + qa[sc, i]
                sa, oa, _, _, _ = step_a(sa, jnp.int32(a))
                sm, om, _, _, _ = step_m(sm, jnp.int32(am))
            else:
                assert mm[0] and not mm[1:].any()  # a padded unit: reserve only
                sm, om, _, _, _ = step_m(sm, jnp.int32(0))


@pytest.mark.slow
def test_training_on_several_sets(zug_set, larger, tmp_path):
    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    write_set(str(a), zug_set)
    write_set(str(b), larger)
    out = tmp_path / "run"
    assert wta_main(["train", "--set", str(a), str(b), "--updates", "2", "--num-envs", "16", "--num-steps", "10",
                     "--seq-len", "5", "--update-epochs", "1", "--num-minibatches", "2", "--hidden", "16",
                     "--chunk", "2", "--out", str(out)]) == 0
    cfg = json.loads((out / "config.json").read_text())
    assert len(cfg["train_set"]) == 2  # both sets recorded
    policy = load_policy(str(out / "params.msgpack"))
    p = set_params(larger)
    t, q = plan_set(policy, p, make_env_data(scenarios_from_set(larger), p))
    assert t.shape == (2, 5)
    other = dict(larger)
    other["params_json"] = np.array(json.dumps({**json.loads(str(larger["params_json"])), "lam": 20.0}))
    with pytest.raises(WtaFileError, match="other model constants"):
        training_data([zug_set, other])
