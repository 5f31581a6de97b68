"""Plasticity diagnostics against NumPy on small fixed arrays, and their columns in a training run."""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wta_jax.agents import diagnostics as D
from wta_jax.agents.gsppo import GsppoConfig
from wta_jax.training.driver import Trainer

from tiny import CHUNK, SEEDS, SHARED


def np_dormant(h, tau=0.025):
    a = np.abs(h.reshape(-1, h.shape[-1])).mean(0)
    return np.mean(a / a.mean() <= tau)


def np_srank(h, delta=0.01):
    s = np.linalg.svd(h, compute_uv=False)
    return int(np.searchsorted(np.cumsum(s) / s.sum(), 1 - delta) + 1)


def test_dormant_share_finds_dead_and_nearly_dead_units():
    rng = np.random.default_rng(0)
    h = np.abs(rng.normal(size=(64, 10))).astype(np.float32)
    h[:, 2] = 0.0  # dead
    h[:, 7] *= 0.01  # active, but at 1 % of the mean: dormant at tau 0.025
    assert np_dormant(h) == 0.2
    np.testing.assert_allclose(float(D.dormant_share(jnp.asarray(h))), 0.2)
    # Entries of weight 0 do not count: a unit alive only on masked-out rows is dormant.
    w = np.ones(64, np.float32)
    w[:8] = 0.0
    h2 = h.copy()
    h2[8:, 4] = 0.0
    h2[:8, 4] = 5.0
    np.testing.assert_allclose(float(D.dormant_share(jnp.asarray(h2), jnp.asarray(w))), 0.3)
    np.testing.assert_allclose(float(D.dormant_share(jnp.asarray(h2))), np_dormant(h2))
    # Extra leading axes are batch axes.
    np.testing.assert_allclose(float(D.dormant_share(jnp.asarray(h.reshape(8, 8, 10)))), 0.2)


def test_srank_of_matrices_of_known_rank():
    rng = np.random.default_rng(1)
    for rank in (1, 3, 8):
        m = (rng.normal(size=(100, rank)) @ rng.normal(size=(rank, 16))).astype(np.float32)
        assert int(D.srank(jnp.asarray(m))) == np_srank(m) <= rank
    full = rng.normal(size=(200, 16)).astype(np.float32)
    assert int(D.srank(jnp.asarray(full))) == np_srank(full) >= 14
    # One dominant direction holding more than 99 % of the singular values' sum: rank 1.
    s = np.diag([1000.0] + [0.5] * 15).astype(np.float32)
    q, _ = np.linalg.qr(rng.normal(size=(16, 16)))
    assert int(D.srank(jnp.asarray((s @ q).astype(np.float32)))) == 1
    # Rows of weight 0 are left out.
    w = np.r_[np.ones(50), np.zeros(50)].astype(np.float32)
    m = np.r_[rng.normal(size=(50, 1)) @ rng.normal(size=(1, 16)), rng.normal(size=(50, 16))].astype(np.float32)
    assert int(D.srank(jnp.asarray(m), jnp.asarray(w))) == 1


def test_saturated_share_and_norms():
    h = np.tile(np.array([[0.999, -0.995, 0.5, 0.1]], np.float32), (5, 1))
    h[0, 1] = -0.2  # unit 1's mean |h| drops below 0.99
    np.testing.assert_allclose(float(D.saturated_share(jnp.asarray(h))), 0.25)
    before = {"params": {"encoder": {"w": jnp.zeros(3)}, "policy": {"w": jnp.ones(2)}, "value": {"w": jnp.ones(1)}}}
    after = jax.tree_util.tree_map(lambda x: x + 1.0, before)
    out = D.parameter_diagnostics(before, after, jnp.asarray(3.0))
    np.testing.assert_allclose([float(out[k]) for k in ("change_encoder", "change_policy", "norm_policy")],
                               [np.sqrt(3), np.sqrt(2), np.sqrt(8)], rtol=1e-6)


@pytest.mark.slow
def test_gsppo_logs_the_diagnostics_every_update(zug_env):
    p, data = zug_env
    on = Trainer(SHARED, p, data, seeds=SEEDS, chunk=CHUNK)  # test_train's program: compiled once per process
    runner, m = on.run_chunk(on.init())
    for col in D.COLUMNS:
        x = np.asarray(m[col])
        assert x.shape == (SEEDS, CHUNK) and np.isfinite(x).all(), col
        if col.startswith(("dormant_", "saturated_")):
            assert ((0 <= x) & (x <= 1)).all(), (col, x)
    assert ((1 <= np.asarray(m["srank_context"])) & (np.asarray(m["srank_context"]) <= SHARED.hidden)).all()
    assert (np.asarray(m["change_encoder"]) > 0).all() and (np.asarray(m["grad_norm"]) > 0).all()
    # They only read the update: without them the run is the same, and their columns are NaN.
    off = Trainer(dataclasses.replace(SHARED, diagnostics=False), p, data, seeds=SEEDS, chunk=CHUNK)
    runner_off, m_off = off.run_chunk(off.init())
    for x, y in zip(jax.tree_util.tree_leaves(runner.params), jax.tree_util.tree_leaves(runner_off.params)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    for col in ("mean_final_J", "entropy", "value_loss"):
        np.testing.assert_array_equal(np.asarray(m[col]), np.asarray(m_off[col]))
    assert np.isnan(np.asarray(m_off["dormant_unit"])).all()


def test_a_feed_forward_network_has_no_gru_to_saturate(zug_env):
    """PPO's layers, read as GSPPO's training reads them (one forward pass on a batch of observations): every
    column finite, the GRU's saturation 0. (The training program is the same code for every variant; compiling
    PPO's whole program here would cost a minute for this one line.)"""
    p, data = zug_env
    cfg = GsppoConfig(algo="ppo", num_envs=16, hidden=16)
    assert not cfg.recurrent
    net, env = cfg.network(), cfg.policy_env(p, data)

    @jax.jit
    def read(key):
        states, obs = jax.vmap(env.reset)(jax.random.split(key, 16))
        first = jnp.ones((16,), bool)
        params = net.init(jax.random.PRNGKey(0), net.initial_carry(16), obs, first)
        # Half-way through the episodes, as the training's probe rows are.
        h, logits, _ = net.apply(params, net.initial_carry(16), obs, first)
        states, _, _, _ = jax.vmap(env.step_state)(states, jnp.argmax(logits, -1))
        obs = jax.vmap(env.observe)(states)
        _, inter = net.apply(params, h, obs, jnp.zeros((16,), bool), mutable=["intermediates"])
        return D.layer_diagnostics(inter["intermediates"], obs, cfg.recurrent)

    out = read(jax.random.PRNGKey(1))
    assert all(np.isfinite(float(v)) for v in out.values()), out
    assert float(out["saturated_gru"]) == 0.0
