"""The RL baselines (Rainbow, discrete SAC, CrossQ): losses against NumPy, masks, the replay buffer, resume,
learning, decoding and the command line."""
from __future__ import annotations

import os

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wta_jax.agents import registry
from wta_jax.agents import rainbow, sac
from wta_jax.agents.networks import BatchRenorm
from wta_jax.agents.replay import (collect_episodes, example_transition, first_observation, make_buffer,
                                   masked_argmax, masked_entropy, masked_log_softmax, n_step_windows, observe)
from wta_jax.policy import load_policy
from wta_jax.plan import plan_set
from wta_jax.agents.registry import config_class
from wta_jax.training.driver import Trainer, train_run

OFF = ("rainbow", "sac", "crossq")


def tiny(algo: str, **kw):
    """A configuration small enough for tests, that still learns on the tiny set."""
    base = dict(num_envs=16, batch_size=32, buffer_size=1024, learning_starts=64, grad_steps=4, hidden=16,
                lr=3e-3)
    base.update({"num_atoms": 41, "v_min": -2.0, "v_max": 38.0, "noisy_sigma": 0.1} if algo == "rainbow"
                else {"critic_hidden": 16, "init_alpha": 0.01})
    if algo == "crossq":  # 3e-3 collapsed to all-reserve plans; with the policy delay of 3, 40 tiny updates
        # are too few policy steps to learn (measured: 7.5 -> 8.5); critics of width 16 did not learn at all
        # (7.65 -> 7.29; 32: 7.18 -> 2.13)
        base.update(lr=1e-3, policy_delay=1, critic_hidden=32)
    base.update(kw)
    return config_class(algo)(**base)


# --------------------------------------------------------------------------------------------- losses
def np_projection(z, tz, p):
    """C51's projection as in the paper (floor and ceiling of each atom's position)."""
    out = np.zeros((tz.shape[0], z.size))
    dz = (z[-1] - z[0]) / (z.size - 1)
    for b in range(tz.shape[0]):
        for j in range(z.size):
            pos = (np.clip(tz[b, j], z[0], z[-1]) - z[0]) / dz
            lo, hi = int(np.floor(pos)), int(np.ceil(pos))
            if lo == hi:
                out[b, lo] += p[b, j]
            else:
                out[b, lo] += p[b, j] * (hi - pos)
                out[b, hi] += p[b, j] * (pos - lo)
    return out


def test_c51_projection_with_terminal_steps_matches_numpy():
    rng = np.random.default_rng(0)
    z = np.linspace(-2.0, 8.0, 11)
    b = 6
    J_t, reward = rng.uniform(3, 6, b), rng.uniform(0, 3, b)
    J_next, discount = J_t - reward, np.array([1.0, 0.9, 0.81, 1.0, 0.5, 1.0])
    terminal = np.array([False, False, True, True, False, True])
    tz = np.array(rainbow.target_atoms(jnp.asarray(z), jnp.asarray(J_t), jnp.asarray(reward),
                                         jnp.asarray(discount), jnp.asarray(terminal), jnp.asarray(J_next)))
    # By hand: not terminal, F_t = (J_t - R - g J_next) + g z; terminal, every atom at the final cost J_t - R.
    want = np.where(terminal[:, None], (J_t - reward)[:, None] + 0 * z, (J_t - reward - discount * J_next)[:, None]
                    + discount[:, None] * z)
    np.testing.assert_allclose(tz, want, rtol=1e-5, atol=1e-5)
    p = rng.dirichlet(np.ones(z.size), size=b)
    tz[0, :3] = [-9.0, 20.0, 8.0]  # outside the support: to its ends
    got = np.asarray(rainbow.categorical_projection(jnp.asarray(z), jnp.asarray(tz), jnp.asarray(p)))
    np.testing.assert_allclose(got, np_projection(z, tz, p), atol=1e-6)
    np.testing.assert_allclose(got.sum(-1), 1.0, atol=1e-6)
    for row in np.flatnonzero(terminal):  # all mass on the two atoms around the final cost, mean kept
        assert np.count_nonzero(got[row] > 1e-9) <= 2
        np.testing.assert_allclose(got[row] @ z, J_t[row] - reward[row], atol=1e-5)


def test_n_step_targets_are_cut_at_episode_ends():
    rng = np.random.default_rng(1)
    r = rng.normal(size=(5, 2)).astype(np.float32)
    n, gamma = 3, 0.9
    total, discount, terminal, k = (np.asarray(x) for x in n_step_windows(jnp.asarray(r), n, gamma))
    for t in range(5):
        steps = min(n, 5 - t)
        np.testing.assert_allclose(total[t], sum(gamma ** j * r[t + j] for j in range(steps)), rtol=1e-5)
        assert k[t] == steps and terminal[t] == (t + steps == 5)
        np.testing.assert_allclose(discount[t], gamma ** steps, rtol=1e-6)


def test_collected_transitions_close_the_episode(small):
    """With gamma = 1, the reward of step t's window is J(t) - J(t + k): the transition's own costs."""
    p, data = small
    cfg = tiny("sac")
    env = cfg.policy_env(p, data)
    act = lambda k, obs: jax.random.categorical(k, jnp.where(obs.action_mask, 0.0, -jnp.inf))  # noqa: E731
    trans, stats, (actions, masks) = jax.jit(lambda k: collect_episodes(env, act, k, jnp.arange(3), 2, 1.0))(
        jax.random.PRNGKey(0))
    n = env.N
    chex.assert_shape(trans.action, (n * 3,))
    np.testing.assert_allclose(trans.reward, trans.state.J - trans.next_state.J, rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(trans.next_state.step, np.minimum(trans.state.step + 2, n))
    np.testing.assert_array_equal(trans.terminal, trans.next_state.step == n)
    np.testing.assert_allclose(stats.ret, trans.reward.reshape(n, 3)[::2].sum(0), rtol=1e-5)
    assert np.take_along_axis(np.asarray(masks), np.asarray(actions)[..., None], -1).all()


def test_discrete_sac_soft_target_and_temperature_with_masks():
    rng = np.random.default_rng(2)
    logits = rng.normal(size=(4, 6)).astype(np.float32)
    mask = np.array([[1, 1, 0, 0, 1, 0], [1, 0, 0, 0, 0, 0], [1, 1, 1, 1, 1, 1], [0, 1, 0, 1, 0, 0]], bool)
    q = rng.normal(size=(4, 6)).astype(np.float32)
    alpha = 0.3
    logp = np.asarray(masked_log_softmax(jnp.asarray(logits), jnp.asarray(mask)))
    v = np.asarray(sac.soft_value(jnp.asarray(np.where(mask, q, 1e6)), jnp.asarray(logp), jnp.asarray(mask),
                                  alpha))
    v_low = np.asarray(sac.soft_value(jnp.asarray(np.where(mask, q, -1e6)), jnp.asarray(logp), jnp.asarray(mask),
                                      alpha))
    want, ent = [], []
    for b in range(4):
        legal = np.flatnonzero(mask[b])
        x = logits[b, legal] - logits[b, legal].max()
        pi = np.exp(x) / np.exp(x).sum()
        want.append(np.sum(pi * (q[b, legal] - alpha * np.log(pi))))
        ent.append(-np.sum(pi * np.log(pi)))
    np.testing.assert_allclose(v, want, rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(v, v_low)  # illegal actions' values never enter the bootstrap
    h = np.asarray(masked_entropy(jnp.asarray(logp), jnp.asarray(mask)))
    np.testing.assert_allclose(h, ent, rtol=1e-5, atol=1e-6)
    assert np.isfinite(h).all() and h[1] == 0.0
    target = np.asarray(sac.target_entropy(jnp.asarray(mask), 0.5))
    np.testing.assert_allclose(target, 0.5 * np.log(mask.sum(-1)), rtol=1e-6)
    y = np.asarray(sac.soft_target(jnp.asarray([1.0, 2.0]), jnp.asarray([0.9, 0.9]), jnp.asarray([False, True]),
                                   jnp.asarray([10.0, 10.0])))
    np.testing.assert_allclose(y, [10.0, 2.0])
    la = jnp.log(0.3)
    loss = float(sac.temperature_loss(la, jnp.asarray(h), jnp.asarray(target)))
    np.testing.assert_allclose(loss, 0.3 * np.mean(h - target), rtol=1e-5)
    grad = float(jax.grad(sac.temperature_loss)(la, jnp.asarray(h), jnp.asarray(target)))
    assert np.sign(grad) == np.sign(np.mean(h - target))  # entropy above its target: alpha falls
    a_loss = float(sac.actor_loss(jnp.asarray(logp), jnp.asarray(np.where(mask, q, 1e6)), jnp.asarray(mask), alpha))
    pis = [np.exp(logp[b]) * mask[b] for b in range(4)]
    want_a = np.mean([np.sum(pis[b] * (alpha * logp[b] - q[b]) * mask[b]) for b in range(4)])
    np.testing.assert_allclose(a_loss, want_a, rtol=1e-5)


def test_branch_entropy_is_the_entropy_of_the_choice_with_masks():
    """``entropy="branch"``: the entropy of reserve-or-target (each target's legal paths summed), its target
    over the legal choices, and the soft value and actor loss built on it, against NumPy; finite gradients
    where a target has no legal path."""
    rng = np.random.default_rng(3)
    L = 2  # actions: reserve, target 0 by paths 0-1, target 1 by paths 0-1
    logits = rng.normal(size=(3, 5)).astype(np.float32)
    mask = np.array([[1, 1, 1, 0, 1], [0, 0, 0, 1, 1], [1, 0, 0, 0, 0]], bool)
    q = rng.normal(size=(3, 5)).astype(np.float32)
    alpha = 0.2
    logp = masked_log_softmax(jnp.asarray(logits), jnp.asarray(mask))
    want_h, want_v, want_n = [], [], []
    for b in range(3):
        pi = np.where(mask[b], np.exp(logits[b] - logits[b][mask[b]].max()), 0.0)
        pi /= pi.sum()
        choice = np.array([pi[0], pi[1:3].sum(), pi[3:5].sum()])
        legal = np.array([mask[b, 0], mask[b, 1:3].any(), mask[b, 3:5].any()])
        h = -np.sum(choice[legal] * np.log(choice[legal]))
        want_h.append(h)
        want_v.append(np.sum(pi * np.where(mask[b], q[b], 0.0)) + alpha * h)
        want_n.append(legal.sum())
    h = np.asarray(sac.policy_entropy(logp, jnp.asarray(mask), L, "branch"))
    np.testing.assert_allclose(h, want_h, rtol=1e-5, atol=1e-6)
    assert h[2] == 0.0 and h[0] < float(masked_entropy(logp, jnp.asarray(mask))[0])  # paths' spread left out
    v = sac.soft_value(jnp.asarray(np.where(mask, q, 1e6)), logp, jnp.asarray(mask), alpha, jnp.asarray(h))
    np.testing.assert_allclose(np.asarray(v), want_v, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.asarray(sac.target_entropy(jnp.asarray(mask), 0.5, L, "branch")),
                               0.5 * np.log(want_n), rtol=1e-6)

    def loss(lg):
        lp = masked_log_softmax(lg, jnp.asarray(mask))
        return sac.actor_loss(lp, jnp.asarray(q), jnp.asarray(mask), alpha,
                              sac.policy_entropy(lp, jnp.asarray(mask), L, "branch"))

    np.testing.assert_allclose(float(loss(jnp.asarray(logits))), -np.mean(want_v),
                               rtol=1e-5)
    assert np.isfinite(np.asarray(jax.grad(loss)(jnp.asarray(logits)))).all()
    with pytest.raises(ValueError, match="entropy"):
        sac.policy_entropy(logp, jnp.asarray(mask), L, "joint")


def test_exploration_draws_a_legal_choice_uniformly_then_a_legal_path():
    """``explore``: reserve or a target with a legal path, each equally likely, then one of its legal paths
    (against the counts of NumPy's enumeration; the learning test rolls out an exploring actor)."""
    mask = np.array([[1, 1, 1, 0, 1, 0, 0], [0, 0, 0, 1, 0, 1, 1], [1, 0, 0, 0, 0, 0, 0]], bool)  # L = 2, K = 3
    want = np.zeros(mask.shape)
    for b in range(3):
        choices = [[0]] * bool(mask[b, 0]) + [[1 + 2 * t + l for l in range(2) if mask[b, 1 + 2 * t + l]]
                                              for t in range(3)]
        choices = [c for c in choices if c]
        for c in choices:
            want[b, c] = 1.0 / (len(choices) * len(c))
    got = np.exp(np.asarray(sac.uniform_choice_logits(jnp.asarray(mask), 2)))
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=0)
    with pytest.raises(ValueError, match="explore"):
        tiny("sac", explore=1.0)
    with pytest.raises(ValueError, match="actor_loss"):
        tiny("crossq", actor_loss="forward")


def test_forward_kl_actor_loss_against_numpy_and_where_the_reverse_kl_vanishes():
    """``actor_loss="forward-kl"``: the cross-entropy of ``softmax(Q / alpha)`` over legal actions and its logit
    gradient ``pi - p*`` (NumPy); on an action the actor has all but ruled out and the critics rate best, SAC's
    reverse-KL gradient is ~0 and the forward KL's is ~-p*."""
    rng = np.random.default_rng(5)
    logits = rng.normal(size=(3, 5)).astype(np.float32)
    mask = np.array([[1, 1, 1, 0, 1], [0, 0, 0, 1, 1], [1, 0, 0, 0, 0]], bool)
    q = rng.normal(size=(3, 5)).astype(np.float32)
    alpha = 0.3

    def np_softmax(x, m):
        e = np.where(m, np.exp(x - x[m].max()), 0.0)
        return e / e.sum()

    pi = np.stack([np_softmax(logits[b], mask[b]) for b in range(3)])
    target = np.stack([np_softmax(q[b] / alpha, mask[b]) for b in range(3)])
    want = -np.mean([np.sum(target[b][mask[b]] * np.log(pi[b][mask[b]])) for b in range(3)])

    def loss(lg):
        return sac.boltzmann_cross_entropy(masked_log_softmax(lg, jnp.asarray(mask)), jnp.asarray(q),
                                           jnp.asarray(mask), alpha)

    np.testing.assert_allclose(float(loss(jnp.asarray(logits))), want, rtol=1e-5)
    grad = np.asarray(jax.grad(loss)(jnp.asarray(logits)))
    np.testing.assert_allclose(np.where(mask, grad, 0.0), np.where(mask, (pi - target) / 3, 0.0), atol=1e-6)
    # The reserve (action 0) ruled out by the actor, rated best by the critics.
    lg = jnp.asarray([[-30.0, 1.0, 1.0, 1.0, 1.0]])
    qq, m1 = jnp.asarray([[1.0, 0.0, 0.0, 0.0, 0.0]]), jnp.ones((1, 5), bool)
    rev = jax.grad(lambda x: sac.actor_loss(masked_log_softmax(x, m1), qq, m1, alpha))(lg)
    fwd = jax.grad(lambda x: sac.boltzmann_cross_entropy(masked_log_softmax(x, m1), qq, m1, alpha))(lg)
    p_star = float(jax.nn.softmax(qq[0] / alpha)[0])
    assert abs(float(rev[0, 0])) < 1e-10 and float(fwd[0, 0]) == pytest.approx(-p_star, rel=1e-5)


def test_the_policy_reads_the_twins_minimum_or_mean():
    q = jnp.asarray([[[1.0, 4.0]], [[3.0, 2.0]]])  # [2 twins, 1 state, 2 actions]
    np.testing.assert_array_equal(sac.twin_q(q), [[1.0, 2.0]])
    np.testing.assert_array_equal(sac.twin_q(q, "mean"), [[2.0, 3.0]])
    with pytest.raises(ValueError, match="twin"):
        sac.twin_q(q, "max")


def test_batch_renormalisation_train_and_inference_match_numpy():
    rng = np.random.default_rng(3)
    x = rng.normal(2.0, 3.0, size=(8, 5, 4)).astype(np.float32)
    mask = rng.random((8, 5)) > 0.3
    m, eps = 0.9, 1e-3
    layer = BatchRenorm(momentum=m, warmup=1, eps=eps, r_max=1.5, d_max=0.5)
    v = layer.init(jax.random.PRNGKey(0), jnp.asarray(x), jnp.asarray(mask), train=True)
    np.testing.assert_array_equal(v["batch_stats"]["steps"], 0)
    sel = x[mask]  # [n, 4] the entries that count
    mu, var = sel.mean(0), sel.var(0)
    y, new = layer.apply(v, jnp.asarray(x + 1e3 * ~mask[..., None]), jnp.asarray(mask), train=True,
                         mutable=["batch_stats"])
    # Warm-up: plain batch normalisation over the masked-in entries (masked-out ones move nothing).
    np.testing.assert_allclose(np.asarray(y)[mask], (sel - mu) / np.sqrt(var + eps), rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(new["batch_stats"]["mean"], (1 - m) * mu, rtol=1e-5)
    np.testing.assert_allclose(new["batch_stats"]["var"], m + (1 - m) * var, rtol=1e-5)
    # After the warm-up: renormalised towards the running statistics, r and d clipped.
    v2 = {"params": v["params"], "batch_stats": new["batch_stats"]}
    y2, _ = layer.apply(v2, jnp.asarray(x), jnp.asarray(mask), train=True, mutable=["batch_stats"])
    run_mu, run_std = (1 - m) * mu, np.sqrt(m + (1 - m) * var + eps)
    r = np.clip(np.sqrt(var + eps) / run_std, 1 / 1.5, 1.5)
    d = np.clip((mu - run_mu) / run_std, -0.5, 0.5)
    np.testing.assert_allclose(np.asarray(y2)[mask], (sel - mu) / np.sqrt(var + eps) * r + d, rtol=1e-4, atol=1e-4)
    # Inference: the running statistics, whatever the batch.
    y3 = layer.apply(v2, jnp.asarray(x), train=False)
    np.testing.assert_allclose(np.asarray(y3), (x - run_mu) / run_std, rtol=1e-4, atol=1e-4)


def test_batch_renormalisation_weighted_statistics_match_numpy():
    """Float weights (CrossQ's action-weighted option layer) give the weighted mean and variance."""
    rng = np.random.default_rng(5)
    x = rng.normal(1.0, 2.0, size=(6, 7, 3)).astype(np.float32)
    w = rng.random((6, 7)).astype(np.float32) * (rng.random((6, 7)) > 0.4)
    eps = 1e-3
    layer = BatchRenorm(warmup=1, eps=eps)
    v = layer.init(jax.random.PRNGKey(0), jnp.asarray(x), jnp.asarray(w), train=True)
    y, _ = layer.apply(v, jnp.asarray(x), jnp.asarray(w), train=True, mutable=["batch_stats"])
    mu = (w[..., None] * x).sum((0, 1)) / w.sum()
    var = (w[..., None] * (x - mu) ** 2).sum((0, 1)) / w.sum()
    np.testing.assert_allclose(np.asarray(y), (x - mu) / np.sqrt(var + eps), rtol=1e-4, atol=1e-4)


def test_crossq_shared_critic_scores_the_reserve_in_the_option_layer(small):
    """CrossQ's critic ('shared'): the reserve's hidden units are normalised with the options' statistics and
    read by the same output layer; the statistics count only legal actions, weighted when weights are given."""
    from wta_jax.agents.networks import OptionQ

    p, data = small
    cfg = tiny("crossq")
    env = cfg.policy_env(p, data)
    obs = jax.jit(lambda: jax.vmap(env.observe)(jax.vmap(env.reset_state)(jnp.arange(4))))()
    critic = OptionQ(hidden=8, norm="shared", brn_warmup=10)
    v = jax.jit(lambda k: critic.init(k, first_observation(env)))(jax.random.PRNGKey(0))
    assert "reserve_out" not in v["params"] and "reserve_norm" not in v["batch_stats"]
    a = obs.action_mask.shape[-1]

    @jax.jit  # op by op, these few calls took over a minute
    def train_apply(obs, weights=None, state_weights=None):
        return critic.apply(v, obs, train=True, weights=weights, state_weights=state_weights,
                            mutable=["batch_stats"])

    q, _ = train_apply(obs)
    chex.assert_shape(q, (4, a))
    # Weights that are 0 on an action leave the statistics (so every Q) as if that action were illegal.
    w = jnp.where(obs.action_mask, 1.0, 0.0).at[:, 0].set(0.0)
    q_w, _ = train_apply(obs, w)
    no_res = obs._replace(action_mask=obs.action_mask.at[:, 0].set(False))
    q_m, _ = train_apply(no_res)
    np.testing.assert_allclose(np.asarray(q_w), np.asarray(q_m), rtol=1e-5, atol=1e-5)
    assert not np.allclose(np.asarray(q_w), np.asarray(q))  # the reserve rows do move the statistics
    # A state of weight 0 (a terminal next state) is out of every layer's statistics: whatever it holds, the
    # other states' Q and the updated running statistics are those of the batch without it.
    rows = jnp.asarray([1.0, 1.0, 1.0, 0.0])
    junk = jax.tree_util.tree_map(lambda x: x.at[3].set(x[3] * 7.0 + 3.0) if x.dtype == jnp.float32 else x, obs)
    q_r, s_r = train_apply(junk, state_weights=rows)
    three = jax.tree_util.tree_map(lambda x: x[:3], obs)
    q_3, s_3 = train_apply(three)
    np.testing.assert_allclose(np.asarray(q_r[:3]), np.asarray(q_3), rtol=1e-5, atol=1e-5)
    chex.assert_trees_all_close(s_r, s_3, rtol=1e-5, atol=1e-6)
    q_j, _ = train_apply(junk)
    assert not np.allclose(np.asarray(q_j[:3]), np.asarray(q_3))  # counted, the junk state moves them


@pytest.mark.slow
def test_crossq_polyak_target_ablation_at_tau_one_is_crossq(small):
    """The ``target_tau`` ablation: at tau 1 the Polyak copies are the critics of the step before, the very
    weights CrossQ bootstraps from, so the run is CrossQ's (to float rounding); at tau 0.1 the bootstrap lags
    and the critics train differently."""
    p, data = small

    def run(tau):
        cfg = tiny("crossq", updates=4, target_tau=tau, diagnostics=False)
        trainer = Trainer(cfg, p, data, chunk=4)
        start = trainer.init()
        runner, _ = trainer.run_chunk(start)
        moved = jax.tree_util.tree_map(lambda x, y: bool(jnp.any(x != y)), runner.critic["params"],
                                       start.critic["params"])
        assert all(jax.tree_util.tree_leaves(moved))  # gradient steps were taken
        return runner

    crossq, same, lagged = run(0.0), run(1.0), run(0.1)
    assert crossq.critic_target is None
    chex.assert_trees_all_close(same.critic["params"], crossq.critic["params"], rtol=1e-4, atol=1e-5)
    chex.assert_trees_all_close(same.critic_target, same.critic["params"])  # tau 1: the copy is the critic
    gap = max(float(jnp.max(jnp.abs(x - y))) for x, y in zip(jax.tree_util.tree_leaves(lagged.critic["params"]),
                                                          jax.tree_util.tree_leaves(crossq.critic["params"])))
    assert gap > 1e-3, gap
    with pytest.raises(ValueError, match="target_tau"):
        tiny("crossq", target_tau=1.5)
    with pytest.raises(ValueError, match="tau must be in"):  # SAC's own target step, the same bounds but 0
        tiny("sac", tau=0.0)


# --------------------------------------------------------------------------------------------- replay
def _items(actions):
    ex = example_transition(2)
    return jax.tree_util.tree_map(lambda x: jnp.zeros((len(actions),) + x.shape, x.dtype), ex)._replace(
        action=jnp.asarray(actions, jnp.int32))


def test_replay_ring_wraps_samples_filled_slots_and_updates_priorities():
    buf = make_buffer(capacity=8, batch_size=4, prioritised=True, priority_exponent=0.5)
    state = buf.add(buf.init(example_transition(2)), _items(range(5)))
    seen = set()
    for i in range(50):  # only the five filled slots are ever drawn, each with a positive probability
        s = buf.sample(state, jax.random.PRNGKey(i))
        seen |= set(np.asarray(s.experience.action).tolist())
        assert (np.asarray(s.probabilities) > 0).all() and (np.asarray(s.indices) < 5).all()
    assert seen == set(range(5))
    state = buf.add(state, _items(range(5, 10)))  # 10 items into 8 slots: 8 and 9 overwrite 0 and 1
    np.testing.assert_array_equal(state.experience.action[0], [8, 9, 2, 3, 4, 5, 6, 7])
    state = buf.set_priorities(state, jnp.asarray([1, 3]), jnp.asarray([4.0, 9.0]))
    from flashbax.buffers import sum_tree

    leaves = np.asarray(sum_tree.get_batch(state.sum_tree_state, jnp.arange(8)))
    np.testing.assert_allclose(leaves[[1, 3]], [2.0, 3.0], rtol=1e-6)  # |delta| ** 0.5, where written
    np.testing.assert_allclose(np.delete(leaves, [1, 3]), 1.0)  # the others keep the initial priority
    uniform = make_buffer(capacity=8, batch_size=4, prioritised=False)
    us = uniform.add(uniform.init(example_transition(2)), _items(range(3)))
    for i in range(20):
        assert set(np.asarray(uniform.sample(us, jax.random.PRNGKey(i)).experience.action).tolist()) <= {0, 1, 2}


# --------------------------------------------------------------------------------------------- programs
@pytest.fixture(scope="module")
def small(zug_env):
    """The tiny Zug set with its exact optima (so the runs log the normalised reward)."""
    from wta_jax.solvers import solve

    p, data = zug_env
    exact = solve("exact", p, data)
    return p, data.replace(J_opt=jnp.asarray(np.where(exact.found, exact.optimum, np.nan), jnp.float32))


@pytest.mark.slow
@pytest.mark.parametrize("algo", OFF)
def test_baseline_learns_resumes_and_decodes(algo, small, tmp_path):
    """A fixed-seed tiny run learns (final J of its last updates below 70 % of its first updates'); an
    interrupted run resumed equals the uninterrupted one; its export plans legal plans; masks hold."""
    p, data = small
    # CrossQ (no target networks, its critics normalised by each batch) learns more slowly here: after 40 tiny
    # updates its final J was still falling fast (7.45, 6.77, 4.68, 3.56, 2.95 over the last five on this CPU;
    # 0.70 of the first five's, on the threshold), so it gets 60.
    cfg = tiny(algo, updates=60 if algo == "crossq" else 40)
    a, b = str(tmp_path / "a"), str(tmp_path / "b")
    train_run(cfg, p, data, a, chunk=20, stream=open(os.devnull, "w"))
    with open(os.path.join(a, "metrics.csv"), encoding="utf-8") as fh:
        rows = [line.split(",") for line in fh.read().splitlines()]
    col = rows[0].index("mean_final_J")
    J = np.array([float(r[col]) for r in rows[1:]])
    assert J[-5:].mean() < 0.7 * J[:5].mean(), (J[:5], J[-5:])
    # The paper's normalised reward -(J / J* - 1) of the same episodes: at most 0, and rising as J falls.
    norm = np.array([float(r[rows[0].index("normalised_reward")]) for r in rows[1:]])
    assert np.all(np.isfinite(norm)) and norm.max() <= 1e-5
    assert norm[-5:].mean() > norm[:5].mean()
    # Plasticity diagnostics every update: shares in [0, 1], ranks at least 1, the network changing once
    # learning has started, and their figure.
    diag = {c: np.array([float(r[rows[0].index(c)]) for r in rows[1:]]) for c in registry.get(algo).DIAGNOSTICS}
    assert "dormant_unit" in diag and all(np.isfinite(x).all() for x in diag.values()), diag
    assert all(((0 <= x) & (x <= 1)).all() for c, x in diag.items() if c.startswith("dormant_"))
    assert (diag["srank_context"] >= 1).all() and (diag["grad_norm"][-5:] > 0).all()
    assert all((x[-5:] > 0).all() for c, x in diag.items() if c.startswith("change_"))
    assert os.path.getsize(os.path.join(a, "diagnostics.png")) > 0
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        train_run(cfg, p, data, b, chunk=20, resume=True, stream=open(os.devnull, "w"))
    train_run(cfg, p, data, b, chunk=20, max_chunks=1, stream=open(os.devnull, "w"))
    train_run(cfg, p, data, b, chunk=20, resume=True, stream=open(os.devnull, "w"))
    with open(os.path.join(a, "metrics.csv"), encoding="utf-8") as fa, open(os.path.join(b, "metrics.csv"),
                                                                              encoding="utf-8") as fb:
        assert fa.read() == fb.read()
    pa, pb = load_policy(os.path.join(a, "params.msgpack")), load_policy(os.path.join(b, "params.msgpack"))
    assert pa.config == cfg  # the same class too (dataclass equality)
    for x, y in zip(jax.tree_util.tree_leaves(pa.params), jax.tree_util.tree_leaves(pb.params)):
        np.testing.assert_array_equal(x, y)
    # Decoding: greedy plans are legal; sampling where there is a stochastic policy, a clear error where not.
    t, q = plan_set(pa, p, data, samples=0)
    assert t.shape == (data.num_scenarios, data.scen.unit_type.shape[1])
    if algo == "rainbow":
        with pytest.raises(ValueError, match="no stochastic policy"):
            plan_set(pa, p, data, samples=4)
    else:
        plan_set(pa, p, data, samples=4, key=jax.random.PRNGKey(0))
    # Masks: the trained network's own acting never takes an illegal action (the soft actor-critics' with
    # half the actions exploring, --explore).
    module = registry.get(algo)
    env = cfg.policy_env(p, data)
    net = cfg.network()
    act = module.make_act(net, pa.params) if algo == "rainbow" else module.make_act(net, pa.params, 0.5)
    _, _, (actions, masks) = jax.jit(lambda k: collect_episodes(env, act, k, jnp.arange(3), 1, 1.0))(
        jax.random.PRNGKey(1))
    assert np.take_along_axis(np.asarray(masks), np.asarray(actions)[..., None], -1).all()


@pytest.mark.slow
def test_rainbow_bootstrap_reads_legal_next_actions_only(small):
    """The double-Q argmax of a real minibatch picks legal actions, and raising every illegal action's value
    changes neither the choice nor the projected target."""
    p, data = small
    cfg = tiny("rainbow", updates=40)  # the learning test's program (compiled once per process)
    tr = Trainer(cfg, p, data, chunk=20)
    runner, _ = tr.run_chunk(tr.init())
    one = jax.tree_util.tree_map(lambda x: x[0], runner)
    env = cfg.policy_env(p, data)
    net = cfg.network()
    buf = make_buffer(cfg.buffer_size, cfg.batch_size, prioritised=True, priority_exponent=cfg.per_alpha)
    batch = buf.sample(one.buffer, jax.random.PRNGKey(0)).experience
    obs_next = observe(env, batch.next_state)
    q = net.apply(one.params, obs_next, method=net.q)
    a_star = np.asarray(masked_argmax(q, obs_next.action_mask))
    mask = np.asarray(obs_next.action_mask)
    assert mask[np.arange(len(a_star)), a_star].all()
    raised = jnp.where(obs_next.action_mask, q, q + 1e6)
    np.testing.assert_array_equal(masked_argmax(raised, obs_next.action_mask), a_star)
    m1 = rainbow.rainbow_target(net, one.params, one.target_params, batch, obs_next, jax.random.PRNGKey(2))
    np.testing.assert_allclose(np.asarray(m1).sum(-1), 1.0, atol=1e-5)


def test_train_command_rejects_options_of_other_algorithms(tmp_path, capsys):
    from wta_jax.cli import main

    assert main(["train", "--algo", "rainbow", "--seq-len", "4", "--set", "x.npz", "--out", str(tmp_path)]) == 2
    assert "--seq-len" in capsys.readouterr().err
    assert main(["train", "--algo", "gsppo", "--n-step", "2", "--set", "x.npz", "--out", str(tmp_path)]) == 2
    assert "--n-step" in capsys.readouterr().err


def test_print_config_gives_each_algorithms_resolved_defaults(capsys):
    """``wta train --algo A --print-config``: the config a run would record in config.json, and nothing made."""
    import dataclasses
    import json

    from wta_jax.cli import main

    for algo in ("gsppo", "ppo", "rainbow", "sac", "crossq"):
        assert main(["train", "--algo", algo, "--print-config", "--lr", "0.002"] if algo in ("rainbow", "sac",
                    "crossq") else ["train", "--algo", algo, "--print-config"]) == 0
        printed = json.loads(capsys.readouterr().out)
        expected = dataclasses.asdict(config_class(algo)(algo=algo))
        if algo in ("rainbow", "sac", "crossq"):
            expected["lr"] = 0.002
        assert printed == json.loads(json.dumps(expected))
