"""Imitation of exact plans: the expert's trajectories replay its plans, bad plans are refused, and a few
gradient steps make the policy take the expert's actions."""
from __future__ import annotations

import os

import chex
import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from wta_jax.env import AssignmentEnv
from wta_jax.agents.imitation import (completion_labels, expert_actions, expert_trajectories, imitation_loss,
                                     make_imitation, policy_trajectories)
from wta_jax.model import cost_set
from wta_jax.policy import load_policy
from wta_jax.solvers import solve


@pytest.fixture(scope="module")
def expert(zug_env):
    p, data = zug_env
    # The default run's GSPPO policy: it never saw exact plans (the shipped one was cloned on them).
    policy = load_policy(os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "checkpoints",
                                      "default", "params.msgpack"))
    env = policy.config.policy_env(p, data)
    res = solve("exact", p, data)
    assert res.found.all()
    actions = expert_actions(res.target, res.path, env.L)
    return p, data, policy, env, res, actions


def test_expert_actions_encode_the_plan():
    target = np.array([[-1, 0, 2]])
    path = np.array([[3, 1, 0]])
    np.testing.assert_array_equal(expert_actions(target, path, num_paths=4), [[0, 2, 9]])


def test_trajectories_replay_the_exact_plans(expert):
    p, data, policy, env, res, actions = expert
    s, n = actions.shape
    traj = expert_trajectories(env, jnp.arange(s), jnp.asarray(actions))
    chex.assert_shape(traj.action, (n, s))
    chex.assert_shape(traj.obs.action_mask, (n, s, 1 + env.K * env.L))
    chex.assert_shape(traj.final_J, (s,))
    # Step 0 observes the reset state, and the environment's own decoding of the actions builds the solved plan.
    states = jax.vmap(env.reset_state)(jnp.arange(s))
    np.testing.assert_allclose(np.asarray(traj.obs.J_now[0]), np.asarray(states.J), rtol=1e-6)
    states = jax.jit(lambda st, a: jax.lax.scan(lambda x, at: (jax.vmap(env.step_state)(x, at)[0], None), st, a)[0])(
        states, jnp.asarray(actions.T))
    np.testing.assert_array_equal(np.asarray(states.target), res.target)
    np.testing.assert_array_equal(np.asarray(states.path)[res.target >= 0], res.path[res.target >= 0])
    np.testing.assert_allclose(np.asarray(traj.final_J), np.asarray(states.J), rtol=1e-6)
    fig = cost_set(data.scen, data.der, p, jnp.asarray(res.target), jnp.asarray(res.path))
    np.testing.assert_allclose(np.asarray(fig.J), res.optimum, rtol=1e-5)


def test_completion_labels_are_best_completions_of_the_states_a_plan_reaches(expert):
    """Along the exact plans the labels are the plans' own actions (no solve); along random legal plans, the
    label at every step is the first decision of a best completion of the plan so far: fixing it keeps the
    completion's optimum (checked by solving anew), and it differs from the plan's own action only where that
    action is worse; a plan with a prefix that no completion covers is marked. The replayed trajectories carry
    the labels, checked legal where the plan stands."""
    from wta_jax.solvers import _numpy_scenario
    from wta_jax.solvers.exact import solve_exact

    p, data, policy, env, res, actions = expert
    labels, ok, solves = completion_labels(data, p, res.target, res.path, env.L,
                                           optimum=(res.target, res.path, res.optimum))
    np.testing.assert_array_equal(labels, actions)
    assert ok.all() and solves == 0
    s_count, n = actions.shape
    seen = {"steps": 0, "left": 0, "dead": 0}
    for seed in range(4):
        plan = solve("random", p, data, seed=seed)
        labels, ok, solves = completion_labels(data, p, plan.target, plan.path, env.L)
        own = expert_actions(plan.target, plan.path, env.L)
        for s in range(s_count):
            d = _numpy_scenario(data, s)
            for i in range(n):
                best = solve_exact(d, p, (plan.target[s, :i], plan.path[s, :i]))
                if best is None:
                    assert not ok[s]
                    seen["dead"] += 1
                    break
                a = int(labels[s, i])
                t, q = (-1, 0) if a == 0 else divmod(a - 1, env.L)
                kept = solve_exact(d, p, (np.append(plan.target[s, :i], t), np.append(plan.path[s, :i], q)))
                assert kept is not None and kept[2] == pytest.approx(best[2], rel=1e-6)
                if a != own[s, i]:  # the plan's own action is worse, or ends in no feasible plan
                    mine = solve_exact(d, p, (plan.target[s, :i + 1], plan.path[s, :i + 1]))
                    assert mine is None or mine[2] > best[2] * (1 + 1e-6)
                seen["steps"] += 1
                seen["left"] += int(a != own[s, i])
            else:
                assert ok[s]
        traj = policy_trajectories(env, jnp.arange(s_count), jnp.asarray(own), jnp.asarray(labels))
        np.testing.assert_array_equal(np.asarray(traj.action), labels.T)
        chex.assert_shape(traj.obs.action_mask, (n, s_count, 1 + env.K * env.L))
    # The random plans leave their best completions, and some reach a state no completion covers.
    assert seen["steps"] >= 20 and seen["left"] >= 5 and seen["dead"] >= 1, seen
    bad = labels.copy()
    bad[0, 0] = 1 + env.K * env.L
    with pytest.raises(ValueError, match="labels are illegal"):
        policy_trajectories(env, jnp.arange(s_count), jnp.asarray(own), jnp.asarray(bad))


def test_an_illegal_expert_action_is_refused(expert):
    p, data, policy, env, res, actions = expert
    bad = actions.copy()
    bad[0, 0] = 1 + env.K * env.L  # one past the last action
    with pytest.raises(ValueError, match="illegal"):
        expert_trajectories(env, jnp.arange(bad.shape[0]), jnp.asarray(bad))


@pytest.mark.slow
def test_a_few_steps_of_imitation_take_the_experts_actions(expert):
    p, data, policy, env, res, actions = expert
    traj = expert_trajectories(env, jnp.arange(actions.shape[0]), jnp.asarray(actions))
    net = policy.network
    tx = optax.adam(3e-3)
    train = jax.jit(make_imitation(net, tx, [traj, traj], batch=2), static_argnums=3)
    params, opt = policy.params, tx.init(policy.params)
    before = imitation_loss(net, params, traj)
    params, opt, metrics = train(params, opt, jax.random.PRNGKey(0), 60)
    after = imitation_loss(net, params, traj)
    chex.assert_shape(metrics["loss"], (60,))
    assert float(after[1][0]) < 0.5 * float(before[1][0])  # cross-entropy
    # The expert's action is the greedy one at 11 of the 12 steps (7 before; lr 3e-3, 60 steps, this seed).
    assert float(before[1][2]) < 0.6 and float(after[1][2]) > 0.9
    # The same key gives the same parameters.
    again = train(policy.params, tx.init(policy.params), jax.random.PRNGKey(0), 60)[0]
    chex.assert_trees_all_equal(params, again)


def test_training_plans_pad_the_exact_plans_of_mixed_sets(zug_ctx, zug_set, params, tmp_path):
    from wta_jax.preprocessing.scenarios import generate_set, write_set
    from wta_jax.agents.imitation import check_expert_actions, replay_plans
    from wta_jax.training.pipeline import training_data, training_plans
    from wta_jax.env import make_env_data
    from wta_jax.io import set_params
    from wta_jax.model import scenarios_from_set
    from wta_jax.solvers import set_plans

    larger = generate_set(zug_ctx, "s1", 2, 8, params, units=5, targets=4, paths=7, progress=False)
    paths = [str(tmp_path / "a.npz"), str(tmp_path / "b.npz")]
    write_set(paths[0], zug_set)
    write_set(paths[1], larger)
    p = set_params(zug_set)
    scen = scenarios_from_set(training_data([zug_set, larger]))
    actions = training_plans(paths, 5, 7)
    chex.assert_shape(actions, (5, 5))
    assert np.all(actions[:3, 4] == 0)  # the padded unit of the smaller set stays in reserve
    data = make_env_data(scen, p, expert_action=actions)
    env = AssignmentEnv(p, data)
    check_expert_actions(env, actions)
    final_J = jax.jit(lambda i, a: replay_plans(env, i, a).final_J)(jnp.arange(5), jnp.asarray(actions))
    optima = np.concatenate([set_plans(path)["J_opt"] for path in paths])
    np.testing.assert_allclose(np.asarray(final_J), optima, rtol=1e-5)
    bad = actions.copy()
    bad[3, 0] = 1 + 4 * 7  # one past the last action of the padded sizes
    with pytest.raises(ValueError, match="illegal"):
        check_expert_actions(env, bad)
    with pytest.raises(ValueError, match="shape"):
        make_env_data(scen, p, expert_action=actions[:, :4])


@pytest.mark.slow
def test_dagger_rounds_train_on_the_policys_own_plans_with_their_labels(expert):
    """``python -m experiments imitation --dagger-rounds``' data: the policy's guarded greedy plans replayed, labelled
    with the best completions; a plan that is already optimal keeps its own actions as labels."""
    from experiments.studies.imitation import own_trajectories
    from wta_jax.plan import plan_set

    p, data, policy, env, res, actions = expert
    traj, stats = own_trajectories(policy.config, policy.params,
                                   [("zug", p, data, res.target, res.path, res.found, res.optimum)])
    t, q = plan_set(policy, p, data)
    own = expert_actions(t, q, env.L)
    s_count, n = own.shape
    chex.assert_shape(traj.action, (n, s_count))
    assert stats["scenarios"] == s_count and stats["dropped"] == 0
    start = jax.vmap(env.reset_state)(jnp.arange(s_count))
    np.testing.assert_allclose(np.asarray(traj.obs.J_now[0]), np.asarray(start.J), rtol=1e-6)
    J = np.asarray(cost_set(data.scen, data.der, p, jnp.asarray(t), jnp.asarray(q)).J)
    optimal = np.isclose(J, res.optimum, rtol=1e-6)
    np.testing.assert_array_equal(np.asarray(traj.action).T[optimal], own[optimal])
    off = np.asarray(traj.action).T != own
    assert stats["steps_off_best"] == pytest.approx(off.sum() / off.size, abs=1e-4)
    np.testing.assert_allclose(np.asarray(traj.final_J), J, rtol=1e-5)
