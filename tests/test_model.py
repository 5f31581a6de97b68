"""docs/model.md sections 3-5: the cost against a loop-based reference, the environment, masks and the return."""
from __future__ import annotations

import itertools

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from reference import random_scenario_arrays, reference_cost, stack
from wta_jax.env import (LATER_FEATURES, OPTION_FEATURES, RESERVE_FEATURES, TARGET_FEATURES, UNIT_FEATURES, AssignmentEnv,
                         initial_J, make_env_data)
from wta_jax.io import WtaFileError, plans_to_arrays
from wta_jax.model import FIGURE_NAMES, cost_set, derive_set, figures_to_dicts, pad_scenarios, scenarios_from_set
from wta_jax.params import Params


@pytest.fixture(scope="module")
def random_set():
    rng = np.random.default_rng(3)
    scens = [random_scenario_arrays(rng, 6, 3, 4, day=d % 2) for d in range(24)]
    return scens, stack(scens)


def random_plans(rng, s, n, k, l, reserve=0.2):
    target = rng.integers(0, k, size=(s, n))
    target[rng.random((s, n)) < reserve] = -1
    return target, rng.integers(0, l, size=(s, n))


def test_cost_matches_loop_reference(random_set):
    scens, data = random_set
    p = Params(supply=(1.2, 1.1, 1.0, 1.2))  # tight supply radius: some paths are not allowed
    rng = np.random.default_rng(0)
    target, path = random_plans(rng, len(scens), 6, 3, 4)
    scen = scenarios_from_set(data)
    fig = figures_to_dicts(cost_set(scen, derive_set(scen, p), p, jnp.asarray(target), jnp.asarray(path)))
    n_bad = 0
    for s, sc in enumerate(scens):
        ref = reference_cost(sc, p.to_dict(), target[s], path[s])
        for name in FIGURE_NAMES:
            if name == "feasible":
                assert fig[s][name] == ref[name]
            else:
                assert fig[s][name] == pytest.approx(ref[name], rel=2e-5, abs=2e-5), (s, name)
        n_bad += ref["V"] >= 1
    assert n_bad > 0  # the check covered plans on paths that are not allowed
    assert {sc["day"] for sc in scens} == {0, 1}


def test_feasible_plans_match_reference_too():
    rng = np.random.default_rng(1)
    sc = random_scenario_arrays(rng, 4, 2, 3, day=0)
    sc["target_fp"] = np.array([1.0, 1.0])
    p = Params()
    data = stack([sc])
    scen = scenarios_from_set(data)
    der = derive_set(scen, p)
    n_feasible = 0
    for plan in itertools.product(range(-1, 2), repeat=4):
        t = np.array(plan)[None]
        q = np.zeros_like(t)
        f = figures_to_dicts(cost_set(scen, der, p, jnp.asarray(t), jnp.asarray(q)))[0]
        ref = reference_cost(sc, p.to_dict(), t[0], q[0])
        assert f["J"] == pytest.approx(ref["J"], rel=2e-5, abs=2e-5)
        assert f["feasible"] == ref["feasible"]
        n_feasible += ref["feasible"]
    assert n_feasible > 0


def test_cost_vmaps_over_plans_and_scenarios(random_set):
    _, data = random_set
    p = Params()
    scen = scenarios_from_set(data)
    der = derive_set(scen, p)
    from wta_jax.model import cost
    rng = np.random.default_rng(2)
    t, q = random_plans(rng, 10, 6, 3, 4)
    many = jax.jit(jax.vmap(jax.vmap(cost, (None, None, None, 0, 0)), (0, 0, None, None, None)),
                   static_argnums=2)(scen, der, p, jnp.asarray(t), jnp.asarray(q))
    chex.assert_shape(many.J, (24, 10))
    one = cost_set(jax.tree_util.tree_map(lambda x: x[:1].repeat(10, 0), scen),
                   jax.tree_util.tree_map(lambda x: x[:1].repeat(10, 0), der), p, jnp.asarray(t), jnp.asarray(q))
    np.testing.assert_allclose(np.asarray(many.J[0]), np.asarray(one.J), rtol=1e-6)


def test_derived_shapes_and_normalisers(random_set):
    _, data = random_set
    p = Params()
    der = derive_set(scenarios_from_set(data), p)
    chex.assert_shape([der.c, der.m, der.web, der.Pdes, der.Ele, der.de], (24, 6, 3, 4))
    chex.assert_shape([der.T0, der.M0, der.De0, der.S0], (24,))
    assert np.all(np.asarray(der.T0) > 0) and np.all(np.asarray(der.De0) > 0)
    assert np.all(np.asarray(der.web) < 1)


def test_padding_is_neutral(random_set):
    scens, data = random_set
    p = Params()
    small = stack([random_scenario_arrays(np.random.default_rng(9), 4, 2, 3) for _ in range(3)])
    padded = pad_scenarios([small, data])
    chex.assert_shape(padded["path_valid"], (27, 6, 3, 4))
    rng = np.random.default_rng(4)
    t, q = random_plans(rng, 3, 4, 2, 3)
    scen_s = scenarios_from_set(small)
    f_small = cost_set(scen_s, derive_set(scen_s, p), p, jnp.asarray(t), jnp.asarray(q))
    scen_p = scenarios_from_set(padded)
    tp = np.full((27, 6), -1)
    qp = np.zeros((27, 6), int)
    tp[:3, :4], qp[:3, :4] = t, q
    f_pad = cost_set(scen_p, derive_set(scen_p, p), p, jnp.asarray(tp), jnp.asarray(qp))
    np.testing.assert_allclose(np.asarray(f_pad.J[:3]), np.asarray(f_small.J), rtol=1e-5)


# --------------------------------------------------------------------------------------------- environment
@pytest.fixture(scope="module")
def env(random_set):
    _, data = random_set
    p = Params(supply=(1.2, 1.1, 1.0, 1.2))
    return AssignmentEnv(p, make_env_data(scenarios_from_set(data), p))


def test_observation_shapes(env):
    state, obs = jax.jit(env.reset_to)(0)
    chex.assert_shape(obs.unit, (UNIT_FEATURES,))
    chex.assert_shape(obs.targets, (env.K, TARGET_FEATURES))
    chex.assert_shape(obs.options, (env.K, env.L, OPTION_FEATURES))
    chex.assert_shape(obs.later, (env.N, env.K, LATER_FEATURES))
    chex.assert_shape(obs.reserve, (RESERVE_FEATURES,))
    chex.assert_shape(obs.action_mask, (1 + env.K * env.L,))
    chex.assert_tree_all_finite((obs.unit, obs.targets, obs.options, obs.later, obs.reserve))


def test_later_units_features(env):
    """``later`` holds exactly the units after the current one with an allowed path to the target: flag,
    firepower and least travel time as documented; the targets' reach feature is their firepower over ``Zs``."""
    reset, step = jax.jit(env.reset_to), jax.jit(env.step)
    for s in range(4):
        state, obs = reset(s)
        der = jax.tree_util.tree_map(lambda x: np.asarray(x[s]), env.data.der)
        zs = np.asarray(env.data.scen.target_fp[s])
        kreal = float(np.asarray(env.data.scen.target_mask[s]).sum())
        nreal = float(np.asarray(env.data.scen.unit_mask[s]).sum())
        for i in range(env.N):
            later = np.asarray(obs.later)
            can = der.allowed.any(-1) & (np.arange(env.N) > i)[:, None]
            assert np.array_equal(later[..., 0] == 1.0, can), (s, i)
            assert np.all(later[~can] == 0.0)
            zrel = der.Z / (der.S0 / nreal)
            np.testing.assert_allclose(later[..., 1], np.where(can, zrel[:, None], 0.0), rtol=1e-5)
            least_c = np.where(der.allowed, der.c, np.inf).min(-1)
            np.testing.assert_allclose(later[..., 6], np.where(can, least_c * kreal / der.T0, 0.0), rtol=1e-5)
            reach = np.where(can, der.Z[:, None], 0.0).sum(0)
            np.testing.assert_allclose(np.asarray(obs.targets[:, 13]), reach / zs, rtol=1e-5, atol=1e-7)
            state, obs, _, _, _ = step(state, 0)
        assert not np.asarray(obs.later).any()  # done: nothing is left to come


def test_masks_hide_exactly_the_named_actions(env):
    p = env.params
    reset, step = jax.jit(env.reset_to), jax.jit(env.step)
    rng = np.random.default_rng(5)
    for s in range(6):
        state, obs = reset(s)
        der = jax.tree_util.tree_map(lambda x: np.asarray(x[s]), env.data.der)
        zs = np.asarray(env.data.scen.target_fp[s])
        for i in range(env.N):
            raw = np.zeros(env.K)
            for u in range(i):
                if int(state.target[u]) >= 0:
                    raw[int(state.target[u])] += der.Z[u]
            expect = der.allowed[i] & (raw + der.Z[i] <= p.z_max * zs + 1e-6)[:, None]
            mask = np.asarray(obs.action_mask)
            assert mask[0]
            assert np.array_equal(mask[1:].reshape(env.K, env.L), expect), (s, i)
            state, obs, _, _, _ = step(state, int(rng.choice(np.flatnonzero(mask))))


def test_return_equals_minus_J_up_to_scenario_constant(env):
    reset, step = jax.jit(env.reset_to), jax.jit(env.step)
    rng = np.random.default_rng(6)
    p = env.params
    for s in range(10):
        state, obs = reset(s)
        total = 0.0
        for _ in range(env.N):
            a = int(rng.choice(np.flatnonzero(np.asarray(obs.action_mask))))
            state, obs, r, done, info = step(state, a)
            total += float(r)
        assert bool(done)
        fig = cost_set(jax.tree_util.tree_map(lambda x: x[s:s + 1], env.data.scen),
                       jax.tree_util.tree_map(lambda x: x[s:s + 1], env.data.der), p,
                       state.target[None], state.path[None])
        const = float(initial_J(p, jax.tree_util.tree_map(lambda x: x[s], env.data.scen)))
        assert total == pytest.approx(const - float(fig.J[0]), abs=1e-4)
        assert float(info.figures.J) == pytest.approx(float(fig.J[0]), abs=1e-5)


def test_cover_penalty_shapes_every_cost_the_policy_sees(random_set, env):
    """With ``cover_penalty = kappa`` the environment's cost is ``J + kappa * (targets short of coverage)``
    (counted by the loop reference): the return, ``J_now`` and every legal option's first feature agree with
    it, while the reported figures stay the model's ``J``."""
    scens, _ = random_set
    kappa = 0.7
    shaped = AssignmentEnv(env.params, env.data, cover_penalty=kappa)
    reset, step = jax.jit(shaped.reset_to), jax.jit(shaped.step)
    rng = np.random.default_rng(8)
    flips = 0
    for s in range(8):
        state, obs = reset(s)
        const = float(initial_J(env.params, jax.tree_util.tree_map(lambda x: x[s], env.data.scen)))
        const += kappa * env.K  # every target starts short
        assert float(obs.J_now) == pytest.approx(const, abs=1e-5)
        total = 0.0
        for _ in range(env.N):
            legal = np.flatnonzero(np.asarray(obs.action_mask))
            for a in legal[1:]:
                _, _, r, _, _ = step(state, int(a))
                j, k = (a - 1) // env.L, (a - 1) % env.L
                assert float(obs.options[j, k, 0]) == pytest.approx(-float(r), abs=1e-5)
            a = int(rng.choice(legal))
            state, obs, r, done, info = step(state, a)
            total += float(r)
            ref = reference_cost(scens[s], env.params.to_dict(), np.asarray(state.target), np.asarray(state.path))
            assert float(obs.J_now) == pytest.approx(ref["J"] + kappa * ref["short"], abs=1e-4)
            assert float(info.figures.J) == pytest.approx(ref["J"], abs=1e-4)
            flips += ref["short"] < env.K
        assert bool(done)
        assert total == pytest.approx(const - float(obs.J_now), abs=1e-4)
    assert flips > 0  # some steps covered a target, so the penalty did change
    with pytest.raises(ValueError, match="cover_penalty"):
        AssignmentEnv(env.params, env.data, cover_penalty=-1.0)


def test_reset_J_is_the_all_reserve_cost(env):
    """reset_state's closed-form J equals the cost of the all-reserve plan, scenario by scenario."""
    p = env.params
    n_s = env.data.num_scenarios
    reserve = jnp.full((n_s, env.N), -1, jnp.int32)
    fig = cost_set(env.data.scen, env.data.der, p, reserve, jnp.zeros_like(reserve))
    for s in range(n_s):
        assert float(env.reset_state(s).J) == pytest.approx(float(fig.J[s]), abs=1e-5)


def test_first_option_feature_is_the_change_of_J(env):
    reset, step = jax.jit(env.reset_to), jax.jit(env.step)
    state, obs = reset(2)
    state, obs, _, _, _ = step(state, int(np.flatnonzero(np.asarray(obs.action_mask))[1]))
    mask = np.asarray(obs.action_mask)
    for a in np.flatnonzero(mask)[1:6]:
        _, _, r, _, _ = step(state, int(a))
        j, k = (a - 1) // env.L, (a - 1) % env.L
        assert float(obs.options[j, k, 0]) == pytest.approx(-float(r), abs=1e-5)


def test_jit_vmap_over_1000_envs_equals_one_at_a_time(env):
    n_env = 1000
    keys = jax.random.split(jax.random.PRNGKey(0), n_env)
    idx = jax.random.randint(jax.random.PRNGKey(1), (n_env,), 0, env.data.num_scenarios)
    acts = jax.random.randint(jax.random.PRNGKey(2), (n_env, env.N), 0, env.num_actions)

    def episode(i, a):
        state, obs = env.reset_to(i)

        def body(carry, act):
            state, obs = carry
            act = jnp.where(obs.action_mask[act], act, 0)
            state, obs, r, d, _ = env.step(state, act)
            return (state, obs), r

        (state, _), rs = jax.lax.scan(body, (state, obs), a)
        return state.target, rs.sum()

    batched_t, batched_r = jax.jit(jax.vmap(episode))(idx, acts)
    single = jax.jit(episode)
    for e in range(0, n_env, 97):
        t, r = single(idx[e], acts[e])
        np.testing.assert_array_equal(np.asarray(t), np.asarray(batched_t[e]))
        assert float(r) == pytest.approx(float(batched_r[e]), abs=1e-5)
    assert keys.shape[0] == n_env


def test_reset_draws_scenarios_from_the_set(env):
    idx = jax.jit(jax.vmap(lambda k: env.reset(k)[0].index))(jax.random.split(jax.random.PRNGKey(0), 200))
    assert len(set(np.asarray(idx).tolist())) > 10


def test_plan_validation_names_scenario_and_unit(random_set):
    _, data = random_set
    full = {k: v for k, v in data.items()}
    n = full["path_valid"].shape[1]
    good = [{"target": [-1] * n, "path": [0] * n} for _ in range(24)]
    plans_to_arrays(good, full)
    bad = [dict(p) for p in good]
    bad[3] = {"target": [-1] * (n - 1), "path": [0] * (n - 1)}
    with pytest.raises(WtaFileError, match="scenario 3: plan has"):
        plans_to_arrays(bad, full)
    bad[3] = {"target": [7] + [-1] * (n - 1), "path": [0] * n}
    with pytest.raises(WtaFileError, match="scenario 3, unit 0: target 7 out of range"):
        plans_to_arrays(bad, full)
    s, i, j, q = [int(x[0]) for x in np.nonzero(~full["path_valid"])]
    bad = [dict(p) for p in good]
    tt = [-1] * n
    tt[i] = j
    qq = [0] * n
    qq[i] = q
    bad[s] = {"target": tt, "path": qq}
    with pytest.raises(WtaFileError, match=f"scenario {s}, unit {i}: path {q} to target {j} does not exist"):
        plans_to_arrays(bad, full)
    with pytest.raises(WtaFileError, match="1 plans for a set of 24"):
        plans_to_arrays(good[:1], full)
